"""Procedural identity crops (NumPy only) for CPU training checks and tests, written in the Market-1501 layout.

Each identity is a fixed random "outfit": head/skin tone, upper-body colour with an optional second colour in
horizontal stripes or a vertical split (jacket), lower-body colour, shoe colour, body width and leg split.
Each image of it varies what a real camera varies: background colour and texture, position and scale jitter of
the figure, brightness/contrast, a colour cast per pseudo-camera, sensor noise, and an occasional occluding
box. So identity is carried by the outfit, not by the image statistics, which makes the task learnable but not
trivially solvable by a global colour histogram.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from reidmot.data.atomic import atomic_write_bytes


def _outfit(rng: np.random.Generator) -> dict:
    return {
        "skin": rng.uniform([120, 80, 60], [240, 200, 170]),
        "hair": rng.uniform(0, 120, 3),
        "top": rng.uniform(0, 255, 3),
        "top2": rng.uniform(0, 255, 3),
        "pattern": int(rng.integers(0, 3)),  # 0 plain, 1 stripes, 2 jacket
        "stripes": int(rng.integers(2, 6)),
        "bottom": rng.uniform(0, 255, 3),
        "shoes": rng.uniform(0, 100, 3),
        "width": rng.uniform(0.45, 0.8),
        "waist": rng.uniform(0.48, 0.6),
        "bag": bool(rng.random() < 0.4),
        "bag_color": rng.uniform(0, 255, 3),
    }


def render_identity(outfit: dict, rng: np.random.Generator, size=(128, 64), camid: int = 1) -> np.ndarray:
    """One ``(H, W, 3)`` uint8 RGB view of ``outfit`` (a dict from the internal outfit generator)."""
    H, W = size
    bg = rng.uniform(40, 220, 3)
    img = np.empty((H, W, 3), np.float64)
    img[:] = bg
    # textured background: random low-frequency blobs
    yy, xx = np.mgrid[0:H, 0:W]
    for _ in range(3):
        cy, cx, r = rng.uniform(0, H), rng.uniform(0, W), rng.uniform(6, 30)
        m = ((yy - cy) ** 2 + (xx - cx) ** 2) < r * r
        img[m] = rng.uniform(30, 230, 3)
    s = rng.uniform(0.85, 1.0)
    top_y = rng.uniform(0.0, 0.08) * H
    bh = (H - top_y) * s
    cx = W / 2 + rng.uniform(-0.08, 0.08) * W
    bw = outfit["width"] * W * s

    def rect(y0, y1, x0, x1, color):
        y0, y1 = int(np.clip(round(y0), 0, H)), int(np.clip(round(y1), 0, H))
        x0, x1 = int(np.clip(round(x0), 0, W)), int(np.clip(round(x1), 0, W))
        if y1 > y0 and x1 > x0:
            img[y0:y1, x0:x1] = color

    head_h = 0.16 * bh
    rect(top_y, top_y + head_h * 0.35, cx - bw * 0.22, cx + bw * 0.22, outfit["hair"])
    rect(top_y + head_h * 0.35, top_y + head_h, cx - bw * 0.2, cx + bw * 0.2, outfit["skin"])
    t0, t1 = top_y + head_h, top_y + outfit["waist"] * bh
    rect(t0, t1, cx - bw / 2, cx + bw / 2, outfit["top"])
    if outfit["pattern"] == 1:
        n = outfit["stripes"]
        for k in range(n):
            if k % 2:
                rect(t0 + (t1 - t0) * k / n, t0 + (t1 - t0) * (k + 1) / n, cx - bw / 2, cx + bw / 2, outfit["top2"])
    elif outfit["pattern"] == 2:
        rect(t0, t1, cx - bw / 2, cx - bw * 0.08, outfit["top2"])
        rect(t0, t1, cx + bw * 0.08, cx + bw / 2, outfit["top2"])
    l1 = top_y + 0.94 * bh
    rect(t1, l1, cx - bw * 0.4, cx - bw * 0.04, outfit["bottom"])
    rect(t1, l1, cx + bw * 0.04, cx + bw * 0.4, outfit["bottom"])
    rect(l1, top_y + bh, cx - bw * 0.42, cx + bw * 0.42, outfit["shoes"])
    if outfit["bag"]:
        side = 1 if rng.random() < 0.5 else -1
        rect(t0 + 0.2 * (t1 - t0), t1, cx + side * bw * 0.5, cx + side * bw * 0.75, outfit["bag_color"])
    if rng.random() < 0.2:  # occluder
        oy = rng.uniform(0.5, 0.9) * H
        rect(oy, H, rng.uniform(0, W / 2), rng.uniform(W / 2, W), rng.uniform(0, 255, 3))
    cam_rng = np.random.default_rng(1000 + camid)
    cast = cam_rng.uniform(0.85, 1.15, 3)
    img = img * cast * rng.uniform(0.75, 1.25) + rng.uniform(-20, 20)
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def make_identity_crops(num_ids: int, images_per_id: int, seed: int = 0, size=(128, 64), num_cams: int = 2, first_pid: int = 1):
    """``(crops, pids, camids)``: ``images_per_id`` views of each of ``num_ids`` procedural identities.

    Views alternate over cameras ``1…num_cams``. Identity ``first_pid + i`` always gets the same outfit for a
    given ``seed``.
    """
    crops, pids, cams = [], [], []
    for i in range(num_ids):
        pid = first_pid + i
        outfit = _outfit(np.random.default_rng([seed, pid]))
        view_rng = np.random.default_rng([seed, pid, 1])
        for j in range(images_per_id):
            cam = j % num_cams + 1
            crops.append(render_identity(outfit, view_rng, size, cam))
            pids.append(pid)
            cams.append(cam)
    return crops, np.asarray(pids), np.asarray(cams)


def _png(img: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def write_synthetic_market(
    out_dir,
    num_train_ids: int = 20,
    num_test_ids: int = 10,
    images_per_id: int = 8,
    seed: int = 0,
    size=(128, 64),
    num_cams: int = 2,
) -> Path:
    """Write a Market-1501-layout folder of procedural identities; test identities are disjoint from training.

    ``query/`` gets one image per (test identity, camera); ``bounding_box_test/`` the rest.
    """
    out = Path(out_dir)
    crops, pids, cams = make_identity_crops(num_train_ids, images_per_id, seed, size, num_cams, first_pid=1)
    for k, (c, p, cam) in enumerate(zip(crops, pids, cams, strict=True)):
        atomic_write_bytes(out / "bounding_box_train" / f"{p:04d}_c{cam}s1_{k:06d}_00.png", _png(c))
    crops, pids, cams = make_identity_crops(num_test_ids, images_per_id, seed, size, num_cams, first_pid=num_train_ids + 1)
    seen = set()
    for k, (c, p, cam) in enumerate(zip(crops, pids, cams, strict=True)):
        folder = "bounding_box_test"
        if (p, cam) not in seen:
            seen.add((p, cam))
            folder = "query"
        atomic_write_bytes(out / folder / f"{p:04d}_c{cam}s1_{k:06d}_00.png", _png(c))
    return out
