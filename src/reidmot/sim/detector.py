"""A simulated 3D pedestrian detector driven by the ground truth and the LiDAR.

For each labelled pedestrian it draws a detection with probability
``(1 - base_miss) * sigmoid((points - points_50) / points_slope)``, where ``points`` is the number
of LiDAR returns on the person in that frame (so occlusion, distance and truncation all lower the
chance), adds position noise that grows with distance and occlusion (more along the viewing ray
than across it), size noise, yaw noise with occasional front/back flips, and a score (a logit-like
real number) that grows with the point count. False positives come from static objects that look
like people to a LiDAR detector (pillars, lamp posts, van corners: temporally persistent "ghosts")
and from clutter anywhere on the ground.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from reidmot.data.detections import Detections3D
from reidmot.geometry.boxes import wrap_angle
from reidmot.geometry.frames import transform_boxes
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.sim.scene import Occluder


@dataclass
class DetectorConfig:
    """Parameters of the simulated detector (distances in metres, angles in radians)."""

    points_50: float = 9.0  # LiDAR points at which half the people are detected
    points_slope: float = 3.0
    base_miss: float = 0.03  # misses even for fully visible people
    lateral_sigma: float = 0.03  # position noise across the viewing ray: sigma = a + b * distance
    lateral_sigma_per_m: float = 0.003
    depth_sigma: float = 0.05  # along the viewing ray
    depth_sigma_per_m: float = 0.006
    occlusion_noise_gain: float = 1.5  # noise multiplier (1 + gain * (1 - visibility))
    size_sigma: float = 0.05  # relative
    yaw_sigma: float = 0.3
    yaw_flip: float = 0.15  # probability of a heading flipped by pi
    score_per_log_point: float = 1.3  # score = a * log(1 + points) + b + N(0, sigma)
    score_offset: float = -1.6
    score_sigma: float = 0.8
    clutter_rate: float = 0.15  # random false positives per frame
    clutter_score: tuple = (-1.0, 1.0)  # mean, sigma
    ghost_score: tuple = (0.6, 1.1)
    max_range: float = 45.0
    person_rate: float = 0.5  # detection-probability factor for seated people (``Person``), reported as pedestrians

    def to_dict(self) -> dict:
        return asdict(self)


def ghost_spot(occ: Occluder, k: int) -> tuple[float, float]:
    """Where an occluder produces its false positives (world ground point)."""
    if occ.is_cylinder:
        return occ.x, occ.z
    c, s = np.cos(occ.ry), np.sin(occ.ry)
    sf = 1.0 if k % 2 == 0 else -1.0
    sl = 1.0 if (k // 2) % 2 == 0 else -1.0
    f, lat = sf * (occ.l / 2 - 0.3), sl * (occ.w / 2 + 0.25)
    return occ.x + f * c + lat * s, occ.z - f * s + lat * c


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def detect_frame(
    rng: np.random.Generator,
    cfg: DetectorConfig,
    gt_boxes: np.ndarray,
    gt_points: np.ndarray,
    gt_visibility: np.ndarray,
    occluders: list[Occluder],
    ground_y: float,
    world_to_cam: np.ndarray,
    P2: np.ndarray,
    image_size: tuple[int, int],
    gt_detect_scale: np.ndarray | None = None,
) -> tuple[Detections3D, np.ndarray]:
    """Detections of one frame and, per ground-truth row, whether it was detected.

    ``gt_boxes (n, 7)`` are camera-frame boxes of the labelled pedestrians, ``gt_points`` their
    LiDAR point counts and ``gt_visibility`` their visible fractions. Random draws happen in a
    fixed order, so a frame's detections depend only on its own generator.
    """
    n = len(gt_boxes)
    u_det = rng.uniform(size=n)
    u_flip = rng.uniform(size=n)
    z = rng.normal(size=(n, 9))
    p_det = (1 - cfg.base_miss) * _sigmoid((gt_points - cfg.points_50) / cfg.points_slope)
    if gt_detect_scale is not None:
        p_det = p_det * np.asarray(gt_detect_scale, dtype=np.float64).reshape(n)
    dist = np.hypot(gt_boxes[:, 0], gt_boxes[:, 2]) if n else np.zeros(0)
    detected = (u_det < p_det) & (dist <= cfg.max_range)
    boxes, scores = [], []
    for i in np.flatnonzero(detected):
        b = gt_boxes[i].copy()
        gain = 1.0 + cfg.occlusion_noise_gain * (1.0 - gt_visibility[i])
        ray = np.array([b[0], b[2]]) / max(dist[i], 1e-6)
        perp = np.array([-ray[1], ray[0]])
        s_lat = (cfg.lateral_sigma + cfg.lateral_sigma_per_m * dist[i]) * gain
        s_dep = (cfg.depth_sigma + cfg.depth_sigma_per_m * dist[i]) * gain
        off = ray * z[i, 0] * s_dep + perp * z[i, 1] * s_lat
        b[0] += off[0]
        b[2] += off[1]
        b[1] += 0.03 * z[i, 2]
        b[4:7] *= np.exp(cfg.size_sigma * z[i, 3:6])
        flip = np.pi if u_flip[i] < cfg.yaw_flip else 0.0
        b[3] = float(wrap_angle(b[3] + cfg.yaw_sigma * z[i, 6] + flip))
        boxes.append(b)
        scores.append(cfg.score_per_log_point * np.log1p(gt_points[i]) + cfg.score_offset + cfg.score_sigma * z[i, 7])
    # false positives: ghosts on static objects, then clutter
    cam_T = world_to_cam
    for k, occ in enumerate(occluders):
        if occ.fp_rate <= 0:
            continue
        u, jx, jz = rng.uniform(), rng.normal(), rng.normal()
        sz, sc, yaw = rng.normal(size=3), rng.normal(), rng.uniform(-np.pi, np.pi)
        if u >= occ.fp_rate:
            continue
        gx, gz = ghost_spot(occ, k)
        h = 1.7 * np.exp(0.05 * sz[0])
        wb = np.array([[gx + 0.08 * jx, ground_y, gz + 0.08 * jz, yaw,
                        0.8 * np.exp(0.08 * sz[1]), 0.65 * np.exp(0.08 * sz[2]), h]])
        boxes.append(transform_boxes(wb, cam_T)[0])
        scores.append(cfg.ghost_score[0] + cfg.ghost_score[1] * sc)
    n_clutter = rng.poisson(cfg.clutter_rate)
    for _ in range(n_clutter):
        zc = rng.uniform(5.0, 35.0)
        xc = rng.uniform(-0.8, 0.8) * zc
        sz = rng.normal(size=3)
        b = np.array([xc, ground_y, zc, rng.uniform(-np.pi, np.pi), 0.8 * np.exp(0.1 * sz[0]), 0.6 * np.exp(0.1 * sz[1]),
                      1.6 * np.exp(0.08 * sz[2])])
        boxes.append(b)  # already in the camera frame (the camera keeps its height)
        scores.append(cfg.clutter_score[0] + cfg.clutter_score[1] * rng.normal())
    if not boxes:
        return Detections3D.empty(), detected
    boxes = np.array(boxes)
    b2d, valid = project_boxes_to_image(boxes, P2, image_size)
    keep = valid & (boxes[:, 2] > 0.5)
    boxes, b2d, scores = boxes[keep], b2d[keep], np.array(scores)[keep]
    alphas = wrap_angle(boxes[:, 3] - np.arctan2(boxes[:, 0], boxes[:, 2]))
    return Detections3D(boxes=boxes, scores=scores, boxes2d=b2d, alphas=alphas,
                        labels=np.array(["Pedestrian"] * len(boxes), dtype=object)), detected
