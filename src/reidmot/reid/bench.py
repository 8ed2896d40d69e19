"""ReID benchmark (``reidmot reid bench``): parameters and embedding throughput of every model × d.

For each model and embedding size: inference parameter count (classifier excluded), and crops/s at the
requested batch sizes (default 1 and 16) with PyTorch and with onnxruntime side by side, on the chosen device
(CPU by default; ``--device cuda`` times the torch backend on a GPU and uses onnxruntime's CUDA provider
when it is installed). Timing: ``warmup`` untimed calls, then the median over ``iters`` calls of the model on
an already preprocessed batch (preprocessing is the same for every model and is excluded). The embedding size
only changes the BNNeck head, so the backbone is built (and exported) once per model and the head swapped.

Plots (matplotlib): FPS vs mAP with the Pareto front marked (needs mAP results: a CSV with columns
``model, embedding_dim, mAP`` such as the one ``reidmot reid eval --results-csv`` writes), and mAP vs embedding
size, one line per model.
"""

from __future__ import annotations

import csv
import io
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from reidmot.data.atomic import atomic_write_bytes, atomic_write_csv
from reidmot.reid.models import BNNeckHead, ModelConfig, ReIDModel, build_model

BENCH_COLUMNS = ("model", "embedding_dim", "params", "input_h", "input_w", "device", "threads")


def _time_calls(fn, warmup: int, iters: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def with_head(model, d: int):
    """A copy of ``model`` sharing its backbone, with a fresh BNNeck head of size ``d`` (eval mode)."""
    c = model.config
    cfg = ModelConfig(c.name, d, 0, "bnneck", c.input_size, c.classifier_scale)
    return ReIDModel(model.backbone, BNNeckHead(model.backbone.out_features, d), cfg).eval()


def bench_models(
    models,
    dims,
    batches=(1, 16),
    iters: int = 10,
    warmup: int = 2,
    threads: int = 2,
    onnx: bool = True,
    device: str = "cpu",
    input_size=None,
    progress: bool = True,
) -> list[dict]:
    """One row per (model, d): ``params`` and ``{torch,onnx}_fps_b{B}`` crops/s (see the module doc)."""
    torch.set_num_threads(threads)
    dev = torch.device(device)
    rows = []
    jobs = [(m, d) for m in models for d in dims]
    bar = tqdm(total=len(jobs), desc="bench", disable=None if progress else True)
    for name in models:
        base = build_model(name, embedding_dim=dims[0], input_size=input_size).eval()
        h, w = base.input_size
        for d in dims:
            model = with_head(base, d) if d != dims[0] else base
            row = {
                "model": name,
                "embedding_dim": d,
                "params": model.num_parameters(),
                "input_h": h,
                "input_w": w,
                "device": device if device != "cpu" else f"cpu ({platform.processor() or 'x86'})",
                "threads": threads,
            }
            model_dev = model.to(dev)
            for b in batches:
                x = torch.randn(b, 3, h, w, device=dev)

                def run(x=x, model_dev=model_dev):
                    with torch.inference_mode():
                        model_dev(x)
                    if dev.type == "cuda":
                        torch.cuda.synchronize()

                row[f"torch_fps_b{b}"] = b / _time_calls(run, warmup, iters)
            if onnx:
                from reidmot.reid.embedder import OnnxEmbedder
                from reidmot.reid.export import export_onnx_bytes

                providers = ["CUDAExecutionProvider", "CPUExecutionProvider"] if dev.type == "cuda" else None
                oe = OnnxEmbedder(export_onnx_bytes(model.cpu()), num_threads=threads, providers=providers)
                model.to(dev)
                for b in batches:
                    xn = np.random.default_rng(0).standard_normal((b, 3, h, w)).astype(np.float32)
                    row[f"onnx_fps_b{b}"] = b / _time_calls(lambda xn=xn, oe=oe: oe._embed_batch(xn), warmup, iters)
            rows.append(row)
            bar.update(1)
            bar.set_postfix(model=name, d=d)
    bar.close()
    return rows


def write_rows_csv(path, rows: list[dict]) -> Path:
    """The benchmark rows as CSV (the standard columns first, floats with 2 decimals), atomically."""
    cols = list(BENCH_COLUMNS)
    for r in rows:
        cols += [k for k in r if k not in cols]
    fmt = [{k: (f"{v:.2f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows]
    return atomic_write_csv(Path(path), fmt, cols)


def read_map_csv(path) -> dict[tuple[str, int], float]:
    """``{(model, embedding_dim): mAP}`` from a CSV with those columns (last row wins)."""
    out = {}
    with open(path, newline="") as fh:
        for i, row in enumerate(csv.DictReader(fh), 2):
            try:
                out[(row["model"], int(row["embedding_dim"]))] = float(row["mAP"])
            except (KeyError, ValueError) as err:
                from reidmot.data.errors import DataFormatError

                raise DataFormatError(path, i, "model/embedding_dim/mAP", str(err)) from None
    return out


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points not dominated in (x, y), both to maximise, sorted by x."""
    idx = []
    for i, (x, y) in enumerate(points):
        dominated = any((x2 >= x and y2 >= y) and (x2 > x or y2 > y) for j, (x2, y2) in enumerate(points) if j != i)
        if not dominated:
            idx.append(i)
    return sorted(idx, key=lambda i: points[i][0])


def _savefig(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=130, bbox_inches="tight")
    return atomic_write_bytes(path, buf.getvalue())


def draw_fps_vs_map(ax, rows: list[dict], maps: dict, fps_key: str = "torch_fps_b1", legend: bool = True) -> list[dict]:
    """Draw the paper's "FPS vs mAP" on ``ax`` (colour = model, marker = d, Pareto front dashed); returns the
    plotted points as ``{model, embedding_dim, fps, mAP, pareto}`` rows (empty when no point has an mAP)."""
    pts, labels = [], []
    for r in rows:
        key = (r["model"], int(r["embedding_dim"]))
        if maps.get(key) is not None and r.get(fps_key) is not None:
            pts.append((float(r[fps_key]), float(maps[key])))
            labels.append(key)
    if not pts:
        return []
    import matplotlib.pyplot as plt

    models = sorted({k[0] for k in labels})
    dims = sorted({k[1] for k in labels})
    markers = "os^Dv<>ph*"
    cmap = plt.get_cmap("tab10")
    for (x, y), (m, d) in zip(pts, labels, strict=True):
        ax.scatter(x, 100 * y, color=cmap(models.index(m) % 10), marker=markers[dims.index(d) % len(markers)], s=50)
    front = pareto_front(pts)
    ax.plot([pts[i][0] for i in front], [100 * pts[i][1] for i in front], "k--", lw=1, label="Pareto front")
    if legend:
        for m in models:
            ax.scatter([], [], color=cmap(models.index(m) % 10), label=m)
        for d in dims:
            ax.scatter([], [], color="gray", marker=markers[dims.index(d) % len(markers)], label=f"d={d}")
        ax.legend(fontsize=7, ncol=2)
    ax.set_xlabel(f"inference speed (crops/s, {fps_key.replace('_', ' ')})")
    ax.set_ylabel("mAP (%)")
    ax.grid(alpha=0.3)
    on_front = set(front)
    return [{"model": m, "embedding_dim": d, "fps": x, "mAP": y, "pareto": i in on_front}
            for i, ((x, y), (m, d)) in enumerate(zip(pts, labels, strict=True))]


def plot_fps_vs_map(rows: list[dict], maps: dict, path, fps_key: str = "torch_fps_b1") -> Path | None:
    """The paper's Fig. "FPS vs mAP": colour = model, marker = d, Pareto front drawn. ``None`` if no mAP."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    if not draw_fps_vs_map(ax, rows, maps, fps_key):
        plt.close(fig)
        return None
    out = _savefig(fig, Path(path))
    plt.close(fig)
    return out


def draw_map_vs_dim(ax, maps: dict, style: str = "o-", suffix: str = "") -> None:
    """Draw the paper's "mAP vs embedding size" on ``ax``: one line per model (``None`` values left out)."""
    import matplotlib.pyplot as plt

    maps = {k: v for k, v in maps.items() if v is not None}
    models = sorted({k[0] for k in maps})
    cmap = plt.get_cmap("tab10")
    for i, m in enumerate(models):
        ds = sorted(d for (mm, d) in maps if mm == m)
        ax.plot(ds, [100 * maps[(m, d)] for d in ds], style, color=cmap(i % 10), label=f"{m}{suffix}")
    ax.set_xscale("log", base=2)
    all_d = sorted({k[1] for k in maps})
    if all_d:
        ax.set_xticks(all_d, [str(d) for d in all_d])
    ax.set_xlabel("embedding size d")
    ax.set_ylabel("mAP (%)")
    ax.grid(alpha=0.3)


def plot_map_vs_dim(maps: dict, path) -> Path | None:
    """The paper's Fig. "mAP vs embedding size": one line per model. ``None`` if no mAP results."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not maps:
        return None
    fig, ax = plt.subplots(figsize=(7, 5))
    draw_map_vs_dim(ax, maps)
    ax.legend(fontsize=8)
    out = _savefig(fig, Path(path))
    plt.close(fig)
    return out
