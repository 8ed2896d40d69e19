"""Export ground-truth crops of every simulated identity as a Market-1501-style ReID dataset.

Layout (what a Market-1501 reader expects)::

    <out>/bounding_box_train/<id:04d>_c<cam>s<seq>_<frame:06d>_<k:02d>.jpg
    <out>/query/...                 one crop per (test identity, camera)
    <out>/bounding_box_test/...     the other crops of the test identities (the gallery)
    <out>/identities.json           global id -> (sequence, track id, split, look-alike group)

* Identities are global over all exported sequences (ids start at 1); train and test identities
  are disjoint, and both members of a look-alike pair go to the same side.
* "Cameras": one simulated camera sees an identity in several *segments* separated by occlusions
  or absences (at least ``gap`` frames); segment ``i`` is camera ``c<i+1>`` (at most 6). An
  identity seen in one segment only is split in two halves (c1, c2). Each segment is a different
  moment, place, lighting and often viewpoint (people turn back behind occluders), so the standard
  protocol (gallery images of the same id *and* camera as the query are ignored) keeps positives.
* ``s<seq>`` is the 1-based index of the sequence among those exported.
* Crops are the labelled 2D boxes (projections of the 3D boxes), widened to the 1:2 aspect ratio,
  resized to ``size`` (Market-1501: 64x128), from frames with occlusion level <= ``max_occlusion``,
  no truncation and a box at least ``min_height`` pixels tall, every ``stride``-th frame.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from reidmot.data.atomic import atomic_write_bytes, atomic_write_text
from reidmot.data.kitti import read_labels, read_seqmap


def _sources(src) -> list[tuple[Path, str]]:
    """(out_root, seq_name) pairs from a SimResult, a list of them, or a simulator output root."""
    from reidmot.sim.simulate import SEQMAP_NAME, SimResult

    if isinstance(src, SimResult):
        return [(Path(src.root), src.seq_name)]
    if isinstance(src, (list, tuple)):
        out = []
        for s in src:
            out += _sources(s)
        return out
    root = Path(src)
    seqmap = root / SEQMAP_NAME
    if not seqmap.is_file():
        raise FileNotFoundError(f"{root} is not a simulator output root (no {SEQMAP_NAME})")
    return [(root, s) for s in read_seqmap(seqmap)]


def _segments(frames: np.ndarray, gap: int) -> np.ndarray:
    """Segment index of each (sorted) frame: a new segment starts after a jump of >= ``gap`` frames."""
    if len(frames) == 0:
        return np.zeros(0, int)
    jumps = np.diff(frames) >= gap
    seg = np.concatenate([[0], np.cumsum(jumps)])
    if seg[-1] == 0 and len(frames) >= 2:  # one segment: split it in halves
        seg = (np.arange(len(frames)) >= len(frames) / 2).astype(int)
    return seg


def export_reid_crops(
    sources,
    out_dir,
    size: tuple[int, int] = (64, 128),
    stride: int = 2,
    min_height: float = 50.0,
    max_occlusion: int = 1,
    gap: int = 5,
    max_per_camera: int = 40,
    test_fraction: float = 0.5,
    seed: int = 0,
    quality: int = 92,
) -> dict:
    """Write Market-1501-style crops of the simulated identities (see the module docstring).

    Args:
        sources: a :class:`SimResult`, a list of them, or a simulator output root (every sequence in
            its seqmap). The sequences must have been simulated with images.
        out_dir: the dataset folder to create (existing crops there are replaced).
        size: crop size ``(width, height)``.
        stride, min_height, max_occlusion: which label rows give crops.
        gap: frames of absence that start a new "camera" segment.
        max_per_camera: at most this many crops per identity and camera (evenly spaced).
        test_fraction: share of identities (look-alike groups kept together) in the test split.
        seed: the split's random seed.

    Returns:
        counts: identities and images per folder.
    """
    from PIL import Image

    out_dir = Path(out_dir)
    folders = {k: out_dir / k for k in ("bounding_box_train", "query", "bounding_box_test")}
    for d in folders.values():
        d.mkdir(parents=True, exist_ok=True)
        for old in d.glob("*.jpg"):
            old.unlink()
    srcs = _sources(sources)
    items = []  # (group key, seq index, root, seq, track id, crops [(frame, box)])
    for si, (root, seq) in enumerate(srcs):
        lab = read_labels(root / "training" / "label_02" / f"{seq}.txt")
        meta_path = root / "sim" / seq / "meta.json"
        tags = {}
        if meta_path.is_file():
            tags = {d["track_id"]: d.get("tags", []) for d in json.loads(meta_path.read_text())["identities"]}
        for tid in np.unique(lab.track_id):
            m = lab.track_id == tid
            frames = lab.frame[m]
            visible = frames[lab.occluded[m] <= 2]
            seg_all = _segments(visible, gap)
            keep = ((lab.occluded[m] <= max_occlusion) & (lab.truncated[m] == 0)
                    & (lab.boxes2d[m, 3] - lab.boxes2d[m, 1] >= min_height) & (frames % stride == 0))
            if not keep.any():
                continue
            seg_of = dict(zip(visible.tolist(), seg_all.tolist(), strict=True))
            crops = [(int(f), lab.boxes2d[m][i], seg_of.get(int(f), 0)) for i, f in enumerate(frames) if keep[i]]
            pair = next((t for t in tags.get(int(tid), []) if t.startswith("pair")), None)
            group = f"{seq}/{pair}" if pair else f"{seq}/{int(tid)}"
            items.append((group, si, root, seq, int(tid), crops))
    if not items:
        raise ValueError("no crops to export: simulate with images and enough frames")
    groups = sorted({it[0] for it in items})
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(groups))
    n_test = max(1, int(round(test_fraction * len(groups)))) if len(groups) > 1 else 0
    test_groups = {groups[i] for i in perm[:n_test]}
    counts = {"train_ids": 0, "test_ids": 0, "bounding_box_train": 0, "query": 0, "bounding_box_test": 0}
    identities = []
    images: dict[tuple, Image.Image] = {}
    for gid, (group, si, root, seq, tid, crops) in enumerate(items, start=1):
        split = "test" if group in test_groups else "train"
        counts[f"{split}_ids"] += 1
        identities.append({"id": gid, "sequence": seq, "root": str(root), "track_id": tid, "split": split,
                           "group": group})
        by_cam: dict[int, list] = {}
        for f, box, seg in crops:
            by_cam.setdefault(min(seg, 5) + 1, []).append((f, box))
        chosen_query = {}
        if split == "test" and len(by_cam) >= 2:
            # one query per camera with at least two crops: the rest stays in the gallery, so every
            # query has a positive from another camera
            for cam, lst in by_cam.items():
                if len(lst) >= 2:
                    chosen_query[cam] = lst[int(rng.integers(len(lst)))][0]
        for cam, lst in sorted(by_cam.items()):
            if len(lst) > max_per_camera:
                sel = np.linspace(0, len(lst) - 1, max_per_camera).round().astype(int)
                keep_f = {lst[i][0] for i in sel} | ({chosen_query[cam]} if cam in chosen_query else set())
                lst = [x for x in lst if x[0] in keep_f]
            for f, box in lst:
                key = (str(root), seq, f)
                if key not in images:
                    with Image.open(root / "training" / "image_02" / seq / f"{f:06d}.png") as im:
                        images.clear()
                        images[key] = im.convert("RGB")
                img = images[key]
                x1, y1, x2, y2 = box
                cx, h = (x1 + x2) / 2, (y2 - y1) * 1.05
                w = max(x2 - x1, h / 2)
                crop = img.crop((int(round(cx - w / 2)), int(round((y1 + y2) / 2 - h / 2)),
                                 int(round(cx + w / 2)), int(round((y1 + y2) / 2 + h / 2))))
                crop = crop.resize(size, Image.BILINEAR)
                if split == "train":
                    folder = "bounding_box_train"
                elif chosen_query.get(cam) == f:
                    folder = "query"
                else:
                    folder = "bounding_box_test"
                name = f"{gid:04d}_c{cam}s{si + 1}_{f:06d}_00.jpg"
                buf = io.BytesIO()
                crop.save(buf, format="JPEG", quality=quality)
                atomic_write_bytes(folders[folder] / name, buf.getvalue())
                counts[folder] += 1
    atomic_write_text(out_dir / "identities.json", json.dumps({"identities": identities, "counts": counts}, indent=1) + "\n")
    return counts
