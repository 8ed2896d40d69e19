"""Plots, image and bird's-eye-view rendering: annotated tracking videos and BEV LiDAR plots."""

from reidmot.viz.bev import plot_bev_lidar
from reidmot.viz.video import BevView, draw_bev, draw_camera, id_colour, render_tracking_video

__all__ = ["BevView", "draw_bev", "draw_camera", "id_colour", "plot_bev_lidar", "render_tracking_video"]
