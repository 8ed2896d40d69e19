"""reidmot: online 3D multi-pedestrian tracking with LiDAR detections and image-based ReID.

Coordinate conventions used throughout (unless a docstring says otherwise):

* 3D boxes are ``[x, y, z, ry, l, w, h]`` in the KITTI *rectified camera* frame
  (x right, y down, z forward, metres); ``(x, y, z)`` is the **bottom centre** of the box,
  ``ry`` the yaw about the camera y axis (radians), ``l`` the extent along the heading,
  ``w`` the lateral extent and ``h`` the height.
* 2D boxes are ``[x1, y1, x2, y2]`` in image pixels.

The core (``geometry``, ``data``, ``tracking``, ``eval``) imports no torch.
"""

__version__ = "0.1.0"
