"""Cheaper crops (issue 20): speed and accuracy of OSNet x0.25 on this CPU, every variant in ONE run.

Variants of the same network (Market-1501 weights from the shared data): input size (256×128, the model's, and
smaller: the network is fully convolutional with global pooling, so the same weights run at any size),
onnxruntime's graph optimisation level (basic vs all) and threads (1 vs 2), int8 quantisation (onnxruntime's static
QDQ quantiser, per-channel weights, calibrated on crops of the VALIDATION seeds; and the dynamic quantiser), and
OpenVINO's CPU runtime when installed. Speed: milliseconds per crop through ``Embedder.embed`` (preprocessing
included) on KITTI-sized crops, batch 1 and chunks of 8, timed round-robin over ``--rounds`` rounds (a change of
machine load hits every variant alike; medians, ratios to the 256×128 fp32 onnxruntime default of the same run).
Accuracy: rank-1 / mAP (Market-1501 protocol) on the simulator's crops of the validation seeds and of the test
seeds (``--max-ids`` identities drawn at random from each; identities never used to choose anything here), and on
the real KITTI crops (sequence 0016, 8 people). A variant over 4× slower than the default is timed only.

    .venv/bin/python benchmarks/bench_embedder_cpu.py --sim-val results/on_demand/val_crops \
        --sim-test results/on_demand/test_crops --out results/bench_embedder_cpu
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from reidmot.reid.embedder import Embedder, OnnxEmbedder

SIZES = ((256, 128), (192, 96), (128, 64))


class _OpenVinoEmbedder(Embedder):
    """OpenVINO CPU runtime on the same ONNX graph (one inference thread, latency hint)."""

    backend = "openvino"

    def __init__(self, onnx_path: str, like: OnnxEmbedder, threads: int = 1):
        import openvino as ov

        core = ov.Core()
        self._compiled = core.compile_model(core.read_model(onnx_path), "CPU",
                                            {"INFERENCE_NUM_THREADS": threads, "PERFORMANCE_HINT": "LATENCY"})
        self.input_size, self.embedding_dim, self.batch_size = like.input_size, like.embedding_dim, like.batch_size
        self.mean, self.std, self.name = like.mean, like.std, like.name + "+openvino"

    def _embed_batch(self, x):
        return self._compiled(x)[0]


def _onnx_session_embedder(path: str, threads: int = 1, level: str = "all") -> OnnxEmbedder:
    return OnnxEmbedder(path, num_threads=threads, graph_optimization=level)


def build_variants(weights: str, work: Path, calib_crops: list, with_openvino: bool) -> dict:
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_dynamic, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    from reidmot.reid.export import export_onnx
    from reidmot.reid.models import load_model
    from reidmot.reid.transforms import IMAGENET_MEAN, IMAGENET_STD, preprocess_crops

    work.mkdir(parents=True, exist_ok=True)
    out = {}
    for size in SIZES:
        tag = f"{size[0]}x{size[1]}"
        path = work / f"osnet_x0_25_{tag}.onnx"
        export_onnx(load_model("osnet_x0_25", weights=weights, input_size=size), path)
        out[f"fp32 {tag}"] = _onnx_session_embedder(str(path))
        if size in ((256, 128), (128, 64)):
            batches = [preprocess_crops(calib_crops[i:i + 8], size, IMAGENET_MEAN, IMAGENET_STD)
                       for i in range(0, len(calib_crops), 8)]

            class Reader(CalibrationDataReader):
                def __init__(self, b=batches):
                    self._it = iter([{"input": x} for x in b])

                def get_next(self):
                    return next(self._it, None)

            pre = work / f"osnet_x0_25_{tag}_pre.onnx"
            quant_pre_process(str(path), str(pre), skip_symbolic_shape=True)
            q = work / f"osnet_x0_25_{tag}_int8.onnx"
            quantize_static(str(pre), str(q), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
            out[f"int8 static {tag}"] = _onnx_session_embedder(str(q))
            if with_openvino:
                out[f"openvino fp32 {tag}"] = _OpenVinoEmbedder(str(path), out[f"fp32 {tag}"])
        if size == (256, 128):
            out[f"fp32 {tag} 2 threads"] = _onnx_session_embedder(str(path), threads=2)
            out[f"fp32 {tag} basic optimisation"] = _onnx_session_embedder(str(path), level="basic")
            dq = work / f"osnet_x0_25_{tag}_int8dyn.onnx"
            quantize_dynamic(str(path), str(dq), weight_type=QuantType.QInt8)
            out[f"int8 dynamic {tag}"] = _onnx_session_embedder(str(dq))
    return out


def kitti_like_crops(n: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    hs = rng.integers(40, 200, n)  # pedestrian crops of KITTI at 5–25 m: 40–200 px tall, aspect 0.41
    return [rng.integers(0, 256, (int(h), max(8, int(0.41 * h)), 3), dtype=np.uint8) for h in hs]


def time_variants(variants: dict, crops: list, rounds: int) -> dict:
    for e in variants.values():
        e.embed(crops[:1])
        e.embed(crops[:8])
    t = {k: {"batch1": [], "chunk8": []} for k in variants}
    for _ in range(rounds):
        for k, e in variants.items():
            t0 = time.perf_counter()
            for c in crops[:8]:
                e.embed([c])
            t[k]["batch1"].append((time.perf_counter() - t0) / 8 * 1000)
            t0 = time.perf_counter()
            e.embed(crops)
            t[k]["chunk8"].append((time.perf_counter() - t0) / len(crops) * 1000)
    return {k: {b: float(np.median(v)) for b, v in d.items()} for k, d in t.items()}


def subsample(split, max_ids: int, seed: int = 0):
    """The query and gallery crops of ``max_ids`` identities drawn at random (all identities when fewer)."""
    from reidmot.data.market1501 import ReIDSplit

    ids = sorted({s.pid for s in split.query})
    if len(ids) <= max_ids:
        return split
    keep = set(np.random.default_rng(seed).choice(ids, max_ids, replace=False).tolist())
    return ReIDSplit(train=[], query=[s for s in split.query if s.pid in keep],
                     gallery=[s for s in split.gallery if s.pid in keep])


def accuracy(variants: dict, splits: dict, skip=()) -> dict:
    from reidmot.reid.evaluation import evaluate_embedder

    res = {}
    for k, e in variants.items():
        res[k] = {}
        if k in skip:
            continue
        for name, split in splits.items():
            m = evaluate_embedder(e, split.query, split.gallery, progress=False)
            res[k][name] = {"rank1": float(m.rank(1)), "mAP": float(m.mAP), "queries": int(m.num_valid_queries)}
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-val", required=True, help="Market-style crops of the validation seeds (query/gallery)")
    ap.add_argument("--sim-test", default=None, help="Market-style crops of the test seeds")
    ap.add_argument("--out", default="results/bench_embedder_cpu")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--crops", type=int, default=32)
    ap.add_argument("--max-ids", type=int, default=50, help="identities evaluated per simulated split (random)")
    a = ap.parse_args()
    from reidmot.data.kitti_reid import read_image_rgb
    from reidmot.data.shared import shared_data_dir
    from reidmot.reid.datasets import load_reid_split

    shared = shared_data_dir()
    if shared is None:
        raise SystemExit("needs the shared data (OSNet weights, KITTI crops): set REIDMOT_SHARED_DATA")
    weights = str(shared / "reid" / "weights" / "osnet_x0_25_market1501.pt")
    out = Path(a.out)
    val = load_reid_split(a.sim_val, "market")
    splits = {"sim_val": subsample(val, a.max_ids)}
    if a.sim_test:
        splits["sim_test"] = subsample(load_reid_split(a.sim_test, "market"), a.max_ids)
    splits["kitti"] = load_reid_split(shared / "kitti" / "tracking", "kitti", cache_dir=out / "kitti-crops",
                                      eval_sequences=("0016",), progress=False)
    calib = [read_image_rgb(s.path) for s in val.gallery[::max(len(val.gallery) // 64, 1)][:64]]  # never a test crop
    import importlib.util

    with_ov = importlib.util.find_spec("openvino") is not None
    variants = build_variants(weights, out / "models", calib, with_ov)
    load0 = os.getloadavg()
    speed = time_variants(variants, kitti_like_crops(a.crops), a.rounds)
    slow = [k for k in variants if speed[k]["chunk8"] > 4 * speed["fp32 256x128"]["chunk8"]]
    acc = accuracy(variants, splits, skip=slow)  # a variant 4× slower than the default is out anyway
    load1 = os.getloadavg()
    base = speed["fp32 256x128"]
    rec = {"machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                       "load_average_before": load0, "load_average_after": load1},
           "speed_ms_per_crop": speed, "accuracy": acc}
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_embedder_cpu.json").write_text(json.dumps(rec, indent=2))
    cols = list(splits)
    print(f"OSNet x0.25 (Market-1501 weights), load average {load0[0]:.1f} → {load1[0]:.1f} on {os.cpu_count()} cores; "
          "ms per crop (median of rounds), ratio to fp32 256x128 of this run; rank-1 / mAP in %")
    print("| variant | ms/crop batch 1 | ms/crop chunks of 8 | ratio (chunks) | "
          + " | ".join(f"{c} rank-1 / mAP" for c in cols) + " |")
    print("|---|---|---|---|" + "---|" * len(cols))
    for k in variants:
        s = speed[k]
        print(f"| {k} | {s['batch1']:.2f} | {s['chunk8']:.2f} | {s['chunk8'] / base['chunk8']:.2f} | "
              + " | ".join(f"{100 * acc[k][c]['rank1']:.1f} / {100 * acc[k][c]['mAP']:.1f}" if c in acc[k]
                           else "(not evaluated: > 4× slower)" for c in cols) + " |")
    print("queries: " + ", ".join(f"{c} {acc['fp32 256x128'][c]['queries']}" for c in cols))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
