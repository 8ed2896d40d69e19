"""Probe: how fast would the tracker be with a *compiled* GIoU3D kernel?

Not part of the package: ``reidmot.geometry`` is NumPy-only by design, and this script exists to
put a number on that choice. It JIT-compiles (numba) a plain scalar GIoU3D per pair —
Sutherland–Hodgman clipping of one footprint by the other for the intersection, a monotone chain
for the convex hull of the eight corners, AB3DMOT's 3D formula — and runs the tracker benchmark of
``bench_tracker.py`` (KITTI val, PointRCNN Pedestrian detections, ``Tracker.update`` only, process
CPU time) once with reidmot's vectorized NumPy GIoU and once with the kernel patched into the
association step, side by side. It first checks that both give the same matrices on every frame.

    pip install numba   # into a scratch environment; reidmot does not depend on it
    python benchmarks/probe_compiled_giou.py [--presets ab3dmot,paper] [--repeats 3]

Skips with a message when numba or the shared KITTI data is absent.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from unittest import mock

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from reidmot.geometry.iou import box3d_giou  # noqa: E402
from reidmot.tracking import association  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_tracker import AB3DMOT_FPS, run_once, val_frames_or_none  # noqa: E402


def build_kernel():
    """The numba GIoU3D matrix function ``(n, 7), (m, 7) -> (n, m)`` (boxes ``[x, y, z, ry, l, w, h]``)."""
    from numba import njit

    @njit(cache=True)
    def corners(b, out):  # bird's-eye-view corners (x, z), counter-clockwise
        c, s = np.cos(b[3]), np.sin(b[3])
        fx, fz = 0.5 * b[4] * c, -0.5 * b[4] * s  # half length along the heading
        lx, lz = 0.5 * b[5] * s, 0.5 * b[5] * c  # half width across it
        out[0, 0], out[0, 1] = b[0] + fx + lx, b[2] + fz + lz
        out[1, 0], out[1, 1] = b[0] - fx + lx, b[2] - fz + lz
        out[2, 0], out[2, 1] = b[0] - fx - lx, b[2] - fz - lz
        out[3, 0], out[3, 1] = b[0] + fx - lx, b[2] + fz - lz

    @njit(cache=True)
    def intersection_area(pa, pb, poly, scratch):
        n = 4
        poly[:4] = pa
        for e in range(4):
            x1, z1 = pb[e, 0], pb[e, 1]
            ex, ez = pb[(e + 1) % 4, 0] - x1, pb[(e + 1) % 4, 1] - z1
            m = 0
            px, pz = poly[n - 1, 0], poly[n - 1, 1]
            ps = ex * (pz - z1) - ez * (px - x1)
            for k in range(n):
                qx, qz = poly[k, 0], poly[k, 1]
                qs = ex * (qz - z1) - ez * (qx - x1)
                if (qs >= 0) != (ps >= 0):  # the edge crosses the clipping line
                    t = ps / (ps - qs)
                    scratch[m, 0], scratch[m, 1] = px + t * (qx - px), pz + t * (qz - pz)
                    m += 1
                if qs >= 0:
                    scratch[m, 0], scratch[m, 1] = qx, qz
                    m += 1
                px, pz, ps = qx, qz, qs
            poly[:m] = scratch[:m]
            n = m
            if n < 3:
                return 0.0
        area = 0.0
        for k in range(n):
            j = (k + 1) % n
            area += poly[k, 0] * poly[j, 1] - poly[k, 1] * poly[j, 0]
        return 0.5 * area

    @njit(cache=True)
    def left_turn(pts, o, a, p):
        return (pts[a, 0] - pts[o, 0]) * (pts[p, 1] - pts[o, 1]) - (pts[a, 1] - pts[o, 1]) * (pts[p, 0] - pts[o, 0]) > 0

    @njit(cache=True)
    def hull_area(pts, chain):
        order = np.argsort(pts[:, 0] + 1e-12 * pts[:, 1])
        k = 0
        for idx in range(8):  # lower chain
            while k >= 2 and not left_turn(pts, chain[k - 2], chain[k - 1], order[idx]):
                k -= 1
            chain[k] = order[idx]
            k += 1
        lower = k + 1
        for idx in range(6, -1, -1):  # upper chain
            while k >= lower and not left_turn(pts, chain[k - 2], chain[k - 1], order[idx]):
                k -= 1
            chain[k] = order[idx]
            k += 1
        area = 0.0
        for i in range(k - 1):
            p, q = chain[i], chain[i + 1]
            area += pts[p, 0] * pts[q, 1] - pts[p, 1] * pts[q, 0]
        return 0.5 * area

    @njit(cache=True)
    def giou_matrix(boxes_a, boxes_b):
        n, m = boxes_a.shape[0], boxes_b.shape[0]
        out = np.empty((n, m))
        pts = np.empty((8, 2))
        poly, scratch = np.empty((16, 2)), np.empty((16, 2))
        chain = np.empty(17, dtype=np.int64)
        for i in range(n):
            a = boxes_a[i]
            corners(a, pts[:4])
            for j in range(m):
                b = boxes_b[j]
                corners(b, pts[4:])
                overlap = min(a[1], b[1]) - max(a[1] - a[6], b[1] - b[6])  # heights [y - h, y], y down
                inter = intersection_area(pts[:4], pts[4:], poly, scratch) * max(overlap, 0.0)
                union = a[4] * a[5] * a[6] + b[4] * b[5] * b[6] - inter
                enclose = hull_area(pts, chain) * (a[6] + b[6] - overlap)
                out[i, j] = inter / max(union, 1e-9) + union / max(enclose, 1e-9) - 1.0
        return out

    return giou_matrix


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default="ab3dmot,paper")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    try:
        kernel = build_kernel()
    except ImportError:
        print("skipped: numba is not installed (pip install numba; reidmot itself does not use it)")
        return 0
    sequences = val_frames_or_none()
    if sequences is None:
        return 0
    n_frames = sum(len(s) for s in sequences)

    matrices = []  # every GIoU call of the ab3dmot run: check the kernel on all of them
    with mock.patch.object(association, "box3d_giou", lambda a, b: matrices.append((a, b)) or box3d_giou(a, b)):
        run_once(sequences, "ab3dmot")
    diff = max(float(np.abs(kernel(a, b) - box3d_giou(a, b)).max()) for a, b in matrices)
    print(f"{len(matrices)} GIoU matrices of the ab3dmot run: largest |numba - reidmot| = {diff:.1e}")
    t0 = time.process_time()
    for a, b in matrices:
        box3d_giou(a, b)
    t1 = time.process_time()
    for a, b in matrices:
        kernel(a, b)
    t2 = time.process_time()
    print(f"GIoU per frame: reidmot (NumPy) {(t1 - t0) / n_frames * 1e6:.0f} µs, numba {(t2 - t1) / n_frames * 1e6:.0f} µs")

    print(f"{'preset':<10} {'GIoU':<7} {'best fps':>9} {'× AB3DMOT':>10}")
    for preset in args.presets.split(","):
        for name, fn in (("numpy", box3d_giou), ("numba", kernel)):
            with mock.patch.object(association, "box3d_giou", fn):
                best = min(run_once(sequences, preset)[1] for _ in range(args.repeats))
            print(f"{preset:<10} {name:<7} {n_frames / best:>9.0f} {n_frames / best / AB3DMOT_FPS[preset]:>9.1f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())
