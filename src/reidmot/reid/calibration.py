"""Calibrated similarity thresholds: the appearance threshold as a property of the embedder.

The paper's 0.9 is calibrated for its own fine-tuned networks; another network's cosine similarities live on
another scale (the Torchreid OSNet x0.25 Market model reaches 0.9 for only 12–25 % of same-identity KITTI
pairs). :func:`calibrate_embedder` measures, on a **validation** set of identity-labelled crops (never the data
the tracker is evaluated on), the cosine-similarity distributions of same-identity pairs and of
different-identity pairs, and picks the threshold ``t`` for a chosen false-match rate ``f``:

    t = the smallest value such that at most ``f`` of the different-identity pairs have ``S ≥ t``

(a match is accepted when ``S ≥ t``, as in the tracker). Same-identity pairs are pairs of crops from
*different cameras* (Market-1501 cameras, the simulator's segments, or contiguous temporal segments for a
single-camera identity), so near-duplicate neighbouring frames do not inflate them. The record — threshold, the
false-match rate asked for and the one reached, the true-match rate at ``t``, both distributions' summaries and
histograms, the data and the weights' SHA-256 — is written atomically as a JSON sidecar next to the weights
(``<weights>.calibration.json``) with a PNG histogram beside it. :func:`load_calibration` reads it back and
refuses a sidecar written for other weights. A tracker config with ``emb_threshold: auto`` takes ``t`` from it
(:func:`reidmot.online.appearance.resolve_emb_threshold`).

NumPy only (matplotlib for the plot); the embedder is any object with ``embed(crops)``.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from reidmot.data.atomic import atomic_write_bytes, atomic_write_json, file_sha256
from reidmot.data.market1501 import ReIDSample

SIDECAR_SUFFIX = ".calibration.json"
PLOT_SUFFIX = ".calibration.png"
#: default false-match rate: 1 % of different-identity pairs are accepted
DEFAULT_FALSE_MATCH_RATE = 0.01
QUANTILES = (0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 0.99)


def model_file(model: str, weights=None) -> Path | None:
    """The file that holds the network's parameters (the weights, or a checkpoint/.onnx given as the model)."""
    if weights is not None:
        return Path(weights)
    p = Path(str(model))
    return p if p.is_file() else None


def sidecar_path(model: str, weights=None) -> Path | None:
    """``<weights file>.calibration.json``, or ``None`` when the model has no file (zoo name, colour histogram)."""
    f = model_file(model, weights)
    return None if f is None else f.with_name(f.name + SIDECAR_SUFFIX)


def threshold_for_false_match_rate(diff: np.ndarray, false_match_rate: float) -> float:
    """Smallest ``t`` with ``mean(diff >= t) <= false_match_rate`` (``diff``: different-identity similarities)."""
    if not 0.0 <= false_match_rate < 1.0:
        raise ValueError(f"false-match rate must be in [0, 1), got {false_match_rate}")
    d = np.sort(np.asarray(diff, np.float64))[::-1]
    if len(d) == 0:
        raise ValueError("no different-identity pairs: calibration needs at least two identities")
    k = int(np.floor(false_match_rate * len(d) + 1e-9))  # false matches allowed
    if k >= len(d):
        return -1.0
    return float(np.nextafter(d[k], np.inf))  # strictly above the (k+1)-th largest: at most k are >= t


def summarize(values: np.ndarray) -> dict:
    v = np.asarray(values, np.float64)
    return {"count": int(len(v)), "mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
            "max": float(v.max()), "quantiles": {f"{q:g}": float(np.quantile(v, q)) for q in QUANTILES}}


def pair_similarities(emb: np.ndarray, pids, camids) -> tuple[np.ndarray, np.ndarray, str]:
    """Cosine similarities of same-identity pairs from different cameras and of different-identity pairs
    (each unordered pair once). Returns ``(same, diff, positives)`` with ``positives`` = ``"cross_camera"``."""
    pids, camids = np.asarray(pids), np.asarray(camids)
    S = np.asarray(emb, np.float64) @ np.asarray(emb, np.float64).T
    iu = np.triu_indices(len(pids), k=1)
    s = S[iu]
    same_id = pids[iu[0]] == pids[iu[1]]
    same_cam = camids[iu[0]] == camids[iu[1]]
    return s[same_id & ~same_cam], s[~same_id], "cross_camera"


def with_segment_cameras(samples: list[ReIDSample], num_segments: int = 2) -> list[ReIDSample]:
    """Identities seen by one camera only get pseudo-cameras: contiguous segments of their (name-ordered)
    crops, so that positives are temporally distant views (KITTI-ReID training crops, single-camera folders)."""
    from reidmot.data.image_folder import assign_pseudo_cameras

    cams = defaultdict(set)
    for s in samples:
        cams[s.pid].add(s.camid)
    single = [s for s in samples if len(cams[s.pid]) == 1]
    multi = [s for s in samples if len(cams[s.pid]) > 1]
    single = sorted(single, key=lambda s: (s.pid, Path(s.path).name))
    return multi + assign_pseudo_cameras(single, num_segments)


def calibration_samples(split) -> list[ReIDSample]:
    """Every labelled crop of a :class:`~reidmot.data.market1501.ReIDSplit` once, for calibration.

    Query and gallery keep their identities; training identities (relabelled ``0…C-1``) are moved above them so
    that the two never share an id. A crop that is both a training and a query/gallery sample (a folder layout
    read with ``eval_fraction=0``, where every identity is also split into query/gallery) is counted once, under
    its query/gallery identity: the folder and Market layouts of the same crops give the same counts.
    """
    evals = list(split.query) + list(split.gallery)
    seen = {str(Path(s.path).resolve()) for s in evals}
    train = [s for s in split.train if str(Path(s.path).resolve()) not in seen]
    if not train:
        return evals
    off = max([s.pid for s in evals] + [0]) + 1  # also lifts train id 0 above the distractor id 0
    return [ReIDSample(s.path, s.pid + off, s.camid) for s in train] + evals


def calibrate_embedder(embedder, samples: list[ReIDSample], false_match_rate: float = DEFAULT_FALSE_MATCH_RATE,
                       max_images: int = 3000, seed: int = 0, bins: int = 50, progress: bool = False) -> dict:
    """Embed ``samples`` (validation crops with identities) and return the calibration record (see the module)."""
    from reidmot.data.kitti_reid import read_image_rgb

    samples = [s for s in samples if s.pid > 0]  # no junk (-1) or distractors (0)
    if len({s.pid for s in samples}) < 2:
        raise ValueError(f"calibration needs crops of at least two identities, got {len({s.pid for s in samples})}")
    if len(samples) > max_images:
        rng = np.random.default_rng(seed)
        samples = [samples[i] for i in sorted(rng.choice(len(samples), max_images, replace=False))]
    samples = with_segment_cameras(samples)
    it = samples
    if progress:
        from tqdm import tqdm

        it = tqdm(samples, desc="calibrate: read crops", leave=False, disable=None)
    crops = [read_image_rgb(s.path) for s in it]
    emb = embedder.embed(crops)
    same, diff, positives = pair_similarities(emb, [s.pid for s in samples], [s.camid for s in samples])
    if len(same) == 0:
        raise ValueError("no same-identity pairs from different cameras/segments: every identity needs >= 2 crops")
    t = threshold_for_false_match_rate(diff, false_match_rate)
    edges = np.linspace(-1.0, 1.0, 2 * bins + 1)
    return {
        "threshold": t,
        "false_match_rate": float(false_match_rate),
        "false_match_rate_reached": float(np.mean(diff >= t)),
        "true_match_rate": float(np.mean(same >= t)),
        "true_match_rate_at_0.9": float(np.mean(same >= 0.9)),
        "false_match_rate_at_0.9": float(np.mean(diff >= 0.9)),
        "positives": positives,
        "num_images": len(samples),
        "num_identities": len({s.pid for s in samples}),
        "same": summarize(same),
        "diff": summarize(diff),
        "histogram": {"edges": edges.tolist(), "same": np.histogram(same, edges)[0].tolist(),
                      "diff": np.histogram(diff, edges)[0].tolist()},
        "embedder": {"name": getattr(embedder, "name", type(embedder).__name__),
                     "backend": getattr(embedder, "backend", ""), "embedding_dim": int(emb.shape[1])},
    }


def plot_calibration(record: dict, path) -> Path:
    """Histogram of same- and different-identity similarities with the threshold (PNG, written atomically)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.asarray(record["histogram"]["edges"])
    centres = 0.5 * (edges[:-1] + edges[1:])
    width = edges[1] - edges[0]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, colour, label in (("diff", "tab:red", "different identity"), ("same", "tab:green", "same identity")):
        counts = np.asarray(record["histogram"][key], np.float64)
        ax.bar(centres, counts / max(counts.sum(), 1.0), width=width, alpha=0.55, color=colour,
               label=f"{label} ({record[key]['count']} pairs)")
    t = record["threshold"]
    ax.axvline(t, color="k", ls="--", label=f"threshold {t:.3f} (false-match rate {record['false_match_rate']:g}, "
                                             f"true-match rate {record['true_match_rate']:.2f})")
    ax.axvline(0.9, color="grey", ls=":", label="paper's 0.9")
    lo = min(record["same"]["min"], record["diff"]["min"]) - 0.05
    ax.set_xlim(max(-1.0, lo), 1.0)
    ax.set_xlabel("cosine similarity")
    ax.set_ylabel("fraction of pairs")
    emb = record.get("embedder", {})
    ax.set_title(f"{emb.get('name', '')} on {Path(str(record.get('data', ''))).name}: "
                 f"{record['num_identities']} ids, {record['num_images']} crops", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(Path(path), buf.getvalue())


def write_calibration(record: dict, model: str, weights=None, output=None, plot: bool = True) -> tuple[Path, Path | None]:
    """Write the record (adds the weights' SHA-256 and a timestamp) to ``output`` or the sidecar next to the
    weights, and the PNG beside it. Returns ``(json path, png path)``."""
    out = Path(output) if output else sidecar_path(model, weights)
    if out is None:
        raise ValueError(f"model {model!r} has no weights file to put the calibration beside: pass --output FILE")
    f = model_file(model, weights)
    rec = dict(record, model=str(model), weights=None if f is None else str(f),
               weights_sha256=None if f is None or not f.is_file() else file_sha256(f),
               created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    png = None
    if plot:
        png = out.with_name(out.name.removesuffix(".json") + ".png") if out.name.endswith(".json") else \
            out.with_name(out.name + ".png")
        rec["plot"] = str(png)
    try:
        atomic_write_json(out, rec)
        if png is not None:
            plot_calibration(rec, png)
    except OSError as err:
        raise ValueError(f"cannot write the calibration to {out} ({err.strerror or err}): pass --output FILE") from None
    return out, png


def load_calibration(model: str, weights=None, path=None) -> dict | None:
    """The calibration record for ``model``/``weights``: from ``path`` (must exist) or the sidecar next to the
    weights (``None`` when there is none). A record written for other weights (SHA-256 differs) is refused."""
    p = Path(path) if path else sidecar_path(model, weights)
    if p is None or not p.is_file():
        if path:
            raise FileNotFoundError(f"{path}: calibration file not found")
        return None
    try:
        rec = json.loads(p.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{p}: not a readable calibration JSON ({err})") from None
    t = rec.get("threshold") if isinstance(rec, dict) else None
    if not isinstance(t, (int, float)) or not -1.0 <= float(t) <= 1.0:
        raise ValueError(f"{p}: field 'threshold' must be a number in [-1, 1], got {t!r}")
    f = model_file(model, weights)
    sha = rec.get("weights_sha256")
    if sha and f is not None and f.is_file() and file_sha256(f) != sha:
        raise ValueError(f"{p}: calibrated for other weights (SHA-256 of {f} differs): recalibrate with "
                         f"'reidmot reid calibrate'")
    rec["path"] = str(p)
    return rec
