"""How far are the simulator's crops from real ones? OSNet x0.25 (Torchreid's Market-1501 weights) on both.

The real side is the only KITTI data with images here: 3 frames of sequence 0016 (frames 2, 7, 12), 8
pedestrians, 24 crops. The simulated side is cut the same way, by the same loader
(:func:`reidmot.data.kitti_reid.cached_kitti_reid`, same filter and box source), from 3 frames 5 apart of
each simulated sequence given (a temporary KITTI layout that links those 3 images). For each side it prints

* rank-1 and mAP (Market-1501 protocol: every crop a query against the crops of the other frames);
* the mean cosine similarity of same-identity and of different-identity pairs (crops of different frames), their
  gap, and the AUC of telling them apart (the chance that a same pair is more similar than a different one).

A simulator that is as hard as the street would give similar numbers on both sides; the same weights on both
sides, so the difference is the domain, not the model.

    .venv/bin/python benchmarks/study_domain_gap.py --sim results/h19-sim/crowd-s3000-f150 ... [--frames 20 25 30]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def three_frame_root(sim_root: Path, frames: list[int], tmp: Path) -> Path:
    """A KITTI tracking layout with the labels and calibration of ``sim_root`` and only ``frames``' images."""
    root = tmp / sim_root.name
    for sub in ("label_02", "calib"):
        shutil.copytree(sim_root / "training" / sub, root / "training" / sub)
    img = root / "training" / "image_02" / "0000"
    img.mkdir(parents=True)
    for f in frames:
        (img / f"{f:06d}.png").symlink_to((sim_root / "training" / "image_02" / "0000" / f"{f:06d}.png").resolve())
    return root


def crops(root: Path, seq: str, cache: Path):
    from reidmot.reid.datasets import load_reid_split

    split = load_reid_split(root, "kitti", cache_dir=cache, eval_sequences=(seq,), progress=False)
    return split.query, split.gallery


def pair_stats(emb: np.ndarray, pids: np.ndarray, frames: np.ndarray) -> dict:
    """Same / different identity similarities over pairs of crops from different frames, and their AUC."""
    sim = emb @ emb.T
    i, j = np.triu_indices(len(emb), 1)
    keep = frames[i] != frames[j]
    i, j = i[keep], j[keep]
    same = pids[i] == pids[j]
    s_same, s_diff = sim[i, j][same], sim[i, j][~same]
    if len(s_same) == 0 or len(s_diff) == 0:
        return {"same": float("nan"), "diff": float("nan"), "auc": float("nan"), "pairs_same": len(s_same)}
    auc = float((s_same[:, None] > s_diff[None, :]).mean() + 0.5 * (s_same[:, None] == s_diff[None, :]).mean())
    return {"same": float(s_same.mean()), "diff": float(s_diff.mean()), "auc": auc, "pairs_same": int(len(s_same)),
            "pairs_diff": int(len(s_diff))}


def measure(embedder, query, gallery) -> dict:
    from reidmot.reid.evaluation import evaluate_embedder, extract_embeddings

    m = evaluate_embedder(embedder, query, gallery, progress=False)
    samples = list(dict.fromkeys(query + gallery))
    emb = extract_embeddings(embedder, samples, 64, False, "all")
    pids = np.array([s.pid for s in samples])
    frames = np.array([Path(s.path).stem.split("_")[2] for s in samples])  # PPPPPPPP_cXsSS_FFFFFF_NN.png
    return {"rank1": float(m.rank(1)), "mAP": float(m.mAP), "queries": int(m.num_valid_queries),
            "identities": len(set(pids.tolist())), "crops": len(samples), **pair_stats(emb, pids, frames)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", nargs="+", required=True, help="simulated sequence roots (reidmot sim / study cache)")
    ap.add_argument("--frames", type=int, nargs=3, default=[20, 25, 30], help="3 frames, 5 apart like KITTI's")
    ap.add_argument("--weights", default=None, help="OSNet x0.25 weights (default: the Market-1501 file in the "
                                                    "shared data)")
    args = ap.parse_args()
    import torch

    from reidmot.data.shared import shared_data_dir
    from reidmot.reid.embedder import build_embedder

    torch.set_num_threads(1)
    shared = shared_data_dir()
    if shared is None:
        raise SystemExit("no shared data ($REIDMOT_SHARED_DATA): the real KITTI crops are needed")
    weights = args.weights or str(shared / "reid" / "weights" / "osnet_x0_25_market1501.pt")
    emb = build_embedder("osnet_x0_25", weights=weights, backend="torch", num_threads=1, input_size=(256, 128))
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        q, g = crops(shared / "kitti" / "tracking", "0016", tmp / "cache-kitti")
        rows.append(("KITTI 0016 (real)", measure(emb, q, g)))
        for s in args.sim:
            root = three_frame_root(Path(s), args.frames, tmp / "roots")
            q, g = crops(root, "0000", tmp / f"cache-{Path(s).name}")
            rows.append((f"{Path(s).name} (simulated)", measure(emb, q, g)))
    print(f"OSNet x0.25, Market-1501 weights ({Path(weights).name}), input 256×128, torch, 1 thread; crops of 3 "
          f"frames per sequence (simulator: frames {args.frames}); pairs of different frames")
    print(f"{'sequence':34} {'ids':>4} {'crops':>5} {'rank-1':>7} {'mAP':>6} {'sim same':>9} {'sim diff':>9} "
          f"{'gap':>6} {'AUC':>6}")
    for name, r in rows:
        print(f"{name:34} {r['identities']:4d} {r['crops']:5d} {100 * r['rank1']:7.1f} {100 * r['mAP']:6.1f} "
              f"{r['same']:9.3f} {r['diff']:9.3f} {r['same'] - r['diff']:6.3f} {r['auc']:6.3f}")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
