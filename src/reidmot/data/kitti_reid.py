"""KITTI-ReID: ground-truth pedestrian crops cut from the KITTI tracking benchmark (``label_02`` +
``image_02``).

Identity = sequence + track id, encoded as ``pid = int(seq) * 10000 + track_id + 1`` (always > 0, so never
confused with Market's junk ``-1`` or distractor ``0``). Filters: class (``Pedestrian`` by default; the
``Person`` sitting class is a distractor of the tracking benchmark and is left out), minimum crop height in
pixels, maximum occlusion level (KITTI: 0 visible, 1 partly, 2 largely occluded, 3 unknown) and maximum
truncation (0…1). KITTI has one camera, so each track is cut into temporal segments that act as
*pseudo-cameras* (:func:`reidmot.data.image_folder.assign_pseudo_cameras`): the standard protocol then
discards
the same-segment near-duplicates but keeps the temporally distant views as positives.

Boxes come either from the label's 2D boxes (``box_source="label"``) or from projecting the 3D ground-truth
boxes through the calibration's ``P2`` (``box_source="projected"``), which is what the tracker sees at run
time
(:func:`reidmot.geometry.project_boxes_to_image`).

:func:`build_kitti_reid` writes the crops in the Market-1501 layout (``bounding_box_train/`` for training
sequences; ``query/`` + ``bounding_box_test/`` for evaluation sequences) plus ``identities.csv``, so
everything
downstream reads one format (:class:`reidmot.data.market1501.Market1501`). No torch here.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from reidmot.data.atomic import atomic_write_bytes, atomic_write_text
from reidmot.data.image_folder import assign_pseudo_cameras, query_gallery_split
from reidmot.data.kitti import KittiTracking
from reidmot.data.market1501 import ReIDSample
from reidmot.geometry.projection import project_boxes_to_image


def kitti_pid(seq: str, track_id: int) -> int:
    """The global identity of track ``track_id`` of sequence ``seq`` (``int(seq)*10000 + track_id + 1``)."""
    if track_id < 0 or track_id >= 9999:
        raise ValueError(f"track id must be in [0, 9999), got {track_id}")
    return int(seq) * 10000 + int(track_id) + 1


# Mean width/height of the KITTI tracking label boxes of visible pedestrians (occlusion <= 1, truncation < 0.1,
# height > 40 px): 0.41 over 9,226 boxes of the 21 training sequences (median 0.39).
PEDESTRIAN_ASPECT = 0.41


def normalize_aspect(boxes2d, aspect: float | None = PEDESTRIAN_ASPECT) -> np.ndarray:
    """Set the width of ``boxes2d (n, 4)`` to ``aspect * height`` about each box's horizontal centre (pixels).

    The 2D hull of a projected 3D pedestrian box is about 1.5× wider than the person (the hull spans the whole
    footprint, arms and legs do not), while its height matches the label box's (median ratio 1.00). Cutting
    ReID crops at the typical pedestrian aspect keeps the height from the 3D box and drops the background
    strips at the sides. ``aspect=None`` returns the boxes unchanged. The result may extend past the image; it
    is clipped when cropping.
    """
    b = np.array(boxes2d, dtype=np.float64).reshape(-1, 4)
    if aspect is None:
        return b
    h = b[:, 3] - b[:, 1]
    cx = 0.5 * (b[:, 0] + b[:, 2])
    b[:, 0] = cx - 0.5 * aspect * h
    b[:, 2] = cx + 0.5 * aspect * h
    return b


def crops_from_boxes3d(image: np.ndarray, boxes, P2, aspect: float | None = PEDESTRIAN_ASPECT):
    """ReID crops of 3D camera-frame boxes ``(n, 7)`` in ``image`` (``(H, W, 3)`` uint8 RGB).

    Projects the boxes through ``P2`` (:func:`reidmot.geometry.project_boxes_to_image`, clipped to the image),
    normalises the aspect ratio (:func:`normalize_aspect`) and cuts the crops.

    Returns:
        ``(crops, boxes2d (n, 4), valid (n,))``: ``crops`` has one array per *valid* box, in order; invalid
        boxes (behind the camera or outside the image) have NaN rows in ``boxes2d``.
    """
    img = np.asarray(image)
    H, W = img.shape[:2]
    b2d, valid = project_boxes_to_image(boxes, P2, image_size=(W, H))
    b2d[valid] = normalize_aspect(b2d[valid], aspect)
    return crop_boxes(img, b2d[valid]), b2d, valid


def read_image_rgb(path) -> np.ndarray:
    """An image file as an ``(H, W, 3)`` uint8 RGB array."""
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


def crop_boxes(image: np.ndarray, boxes2d, min_size: int = 1) -> list[np.ndarray]:
    """Cut ``boxes2d (n, 4)`` ``[x1, y1, x2, y2]`` (pixels, inclusive-exclusive after rounding) out of
    ``image``.

    Coordinates are rounded to the nearest pixel and clipped to the image; a box thinner than ``min_size``
    pixels is widened around its centre so every returned crop is at least ``min_size`` × ``min_size``.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3), got {img.shape}")
    H, W = img.shape[:2]
    out = []
    for b in np.asarray(boxes2d, dtype=np.float64).reshape(-1, 4):
        if not np.all(np.isfinite(b)):
            raise ValueError(f"non-finite 2D box {b.tolist()}")
        x1, y1, x2, y2 = (int(round(v)) for v in b)
        x1, x2 = max(0, min(x1, W - 1)), max(0, min(x2, W))
        y1, y2 = max(0, min(y1, H - 1)), max(0, min(y2, H))
        if x2 - x1 < min_size:
            c = (x1 + x2) // 2
            x1, x2 = max(0, c - min_size // 2), min(W, max(0, c - min_size // 2) + min_size)
        if y2 - y1 < min_size:
            c = (y1 + y2) // 2
            y1, y2 = max(0, c - min_size // 2), min(H, max(0, c - min_size // 2) + min_size)
        out.append(np.ascontiguousarray(img[y1:y2, x1:x2]))
    return out


@dataclass
class KittiCrop:
    """One ground-truth pedestrian crop: identity, sequence, frame, track id, 2D box (pixels) and pixels."""

    pid: int
    seq: str
    frame: int
    track_id: int
    box2d: np.ndarray
    occluded: int
    truncated: float
    image: np.ndarray | None = None


@dataclass(frozen=True)
class KittiReIDFilter:
    """Which label rows become crops. ``min_height`` in pixels of the 2D box used for the crop."""

    classes: tuple[str, ...] = ("Pedestrian",)
    min_height: float = 25.0
    max_occlusion: int = 1
    max_truncation: float = 0.5
    frame_stride: int = 1
    aspect: float | None = PEDESTRIAN_ASPECT  # projected boxes only (see normalize_aspect)


def iter_sequence_crops(
    root,
    seq: str,
    frames: Iterable[int] | None = None,
    box_source: str = "projected",
    filt: KittiReIDFilter | None = None,
    split: str = "training",
    load_images: bool = True,
) -> Iterator[KittiCrop]:
    """Yield the filtered pedestrian crops of one sequence, frame by frame (frames without an image are
    skipped).

    Args:
        root: folder holding ``training/`` (the KITTI tracking root).
        seq: sequence name, e.g. ``"0016"``.
        frames: frame indices to use (default: every labelled frame, subsampled by ``filt.frame_stride``).
        box_source: ``"projected"`` (3D box through ``P2``) or ``"label"`` (the label's 2D box).
    """
    if box_source not in ("projected", "label"):
        raise ValueError(f"box_source must be 'projected' or 'label', got {box_source!r}")
    filt = filt or KittiReIDFilter()
    sequence = KittiTracking(root, split=split).sequence(seq)
    labels = sequence.labels().of_class(*filt.classes)
    calib = sequence.calibration() if box_source == "projected" else None
    all_frames = np.unique(labels.frame)
    if frames is None:
        frames = all_frames[:: max(1, filt.frame_stride)]
    for f in frames:
        f = int(f)
        path = sequence.image_path(f)
        if not path.is_file():
            continue
        lab = labels.in_frame(f)
        if len(lab) == 0:
            continue
        img = read_image_rgb(path)
        H, W = img.shape[:2]
        if box_source == "projected":
            b2d, valid = project_boxes_to_image(lab.boxes, calib.P2, image_size=(W, H))
            b2d[valid] = normalize_aspect(b2d[valid], filt.aspect)
        else:
            b2d = lab.boxes2d.copy()
            b2d[:, [0, 2]] = np.clip(b2d[:, [0, 2]], 0, W - 1)
            b2d[:, [1, 3]] = np.clip(b2d[:, [1, 3]], 0, H - 1)
            valid = (b2d[:, 2] > b2d[:, 0]) & (b2d[:, 3] > b2d[:, 1])
        height = b2d[:, 3] - b2d[:, 1]
        keep = (
            valid
            & (np.nan_to_num(height) >= filt.min_height)
            & (lab.occluded <= filt.max_occlusion)
            & (lab.truncated <= filt.max_truncation)
            & (lab.track_id >= 0)
        )
        idx = np.nonzero(keep)[0]
        crops = crop_boxes(img, b2d[idx]) if (load_images and len(idx)) else [None] * len(idx)
        for i, c in zip(idx, crops, strict=True):
            tid = int(lab.track_id[i])
            yield KittiCrop(
                kitti_pid(seq, tid),
                seq,
                f,
                tid,
                b2d[i].copy(),
                int(lab.occluded[i]),
                float(lab.truncated[i]),
                c,
            )


def _png_bytes(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def build_kitti_reid(
    root,
    out_dir,
    train_sequences: Iterable[str] = (),
    eval_sequences: Iterable[str] = (),
    box_source: str = "projected",
    filt: KittiReIDFilter | None = None,
    num_pseudo_cams: int = 2,
    queries_per_camera: int = 1,
    progress: bool = True,
) -> dict:
    """Write KITTI-ReID in the Market-1501 layout under ``out_dir``; returns counts per folder.

    Training sequences go to ``bounding_box_train/``; evaluation sequences are split per identity into
    ``query/`` and ``bounding_box_test/`` with pseudo-cameras (see the module doc). File names are
    ``{pid:08d}_c{cam}s{seq}_{frame:06d}_00.png``; ``identities.csv`` maps ``pid`` to ``(seq, track_id)``.
    Every file is written atomically. Images absent from ``image_02`` are skipped.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    filt = filt or KittiReIDFilter()
    counts = {"bounding_box_train": 0, "query": 0, "bounding_box_test": 0}
    ident_rows: dict[int, tuple[str, int, str]] = {}

    def write(folder: str, s: ReIDSample, crop: KittiCrop):
        name = f"{s.pid:08d}_c{s.camid}s{int(crop.seq)}_{crop.frame:06d}_00.png"
        atomic_write_bytes(out_dir / folder / name, _png_bytes(crop.image))
        counts[folder] += 1

    for role, seqs in (("train", list(train_sequences)), ("eval", list(eval_sequences))):
        for seq in tqdm(seqs, desc=f"KITTI-ReID {role}", disable=None if progress else True):
            crops = list(iter_sequence_crops(root, seq, box_source=box_source, filt=filt))
            # samples ordered by (track, frame) so pseudo-cameras are contiguous time segments
            crops.sort(key=lambda c: (c.pid, c.frame))
            samples = [ReIDSample(f"{i}", c.pid, 1) for i, c in enumerate(crops)]
            for c in crops:
                ident_rows[c.pid] = (c.seq, c.track_id, role)
            if role == "train":
                for s, c in zip(samples, crops, strict=True):
                    write("bounding_box_train", s, c)
                continue
            samples = assign_pseudo_cameras(samples, num_pseudo_cams)
            q, g = query_gallery_split(samples, queries_per_camera)
            for folder, part in (("query", q), ("bounding_box_test", g)):
                for s in part:
                    write(folder, s, crops[int(s.path)])
    lines = ["pid,sequence,track_id,role"] + [f"{p},{s},{t},{r}" for p, (s, t, r) in sorted(ident_rows.items())]
    atomic_write_text(out_dir / "identities.csv", "\n".join(lines) + "\n")
    return counts


KITTI_REID_CACHE_VERSION = "kitti-reid-v2"


def _sha256(path: Path) -> str:
    from reidmot.data.atomic import file_sha256

    if not path.is_file():
        return "absent"
    return file_sha256(path)


def kitti_reid_cache_key(
    root,
    train_sequences: Iterable[str] = (),
    eval_sequences: Iterable[str] = (),
    box_source: str = "projected",
    filt: KittiReIDFilter | None = None,
    num_pseudo_cams: int = 2,
    queries_per_camera: int = 1,
) -> str:
    """Content hash of everything a KITTI-ReID export depends on: the resolved root, both sequence lists (in
    order), for every sequence the SHA-256 of its label and calibration files and the names, sizes and
    modification times of its images, the box source, the filter, the pseudo-camera and query settings."""
    import hashlib
    import json
    from dataclasses import asdict

    filt = filt or KittiReIDFilter()
    tracking = KittiTracking(root)
    h = hashlib.sha256()
    head = {"version": KITTI_REID_CACHE_VERSION, "root": str(Path(root).resolve()),
            "train": [str(s) for s in train_sequences], "eval": [str(s) for s in eval_sequences],
            "box_source": box_source, "filter": asdict(filt), "pseudo_cams": int(num_pseudo_cams),
            "queries_per_camera": int(queries_per_camera)}
    h.update(json.dumps(head, sort_keys=True, default=list).encode())
    for seq in sorted(set(head["train"]) | set(head["eval"])):
        sq = tracking.sequence(seq)
        h.update(f"|{seq}|{_sha256(sq.label_path)}|{_sha256(sq.calib_path)}|".encode())
        img_dir = sq.root / "image_02" / seq
        if img_dir.is_dir():
            for p in sorted(img_dir.iterdir()):
                st = p.stat()
                h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:20]


def cached_kitti_reid(
    root,
    cache_dir,
    train_sequences: Iterable[str] = (),
    eval_sequences: Iterable[str] = (),
    box_source: str = "projected",
    filt: KittiReIDFilter | None = None,
    num_pseudo_cams: int = 2,
    progress: bool = True,
) -> Path:
    """The KITTI-ReID export for exactly these inputs, under ``cache_dir/kitti-reid-<key>/`` (built when absent).

    The key is :func:`kitti_reid_cache_key`, so a cache built for other sequences, labels, images, filters or
    crop settings is never reused. The export is built in a temporary folder and renamed into place when
    complete; an export without a single crop is not kept (``ValueError`` naming the sequences and the image
    folders), so it cannot poison later runs.
    """
    import os
    import shutil

    train_sequences, eval_sequences = [str(s) for s in train_sequences], [str(s) for s in eval_sequences]
    key = kitti_reid_cache_key(root, train_sequences, eval_sequences, box_source, filt, num_pseudo_cams)
    cache = Path(cache_dir)
    final = cache / f"kitti-reid-{key}"
    if (final / "identities.csv").is_file():
        return final
    tmp = cache / f".tmp-kitti-reid-{key}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        counts = build_kitti_reid(root, tmp, train_sequences, eval_sequences, box_source=box_source, filt=filt,
                                  num_pseudo_cams=num_pseudo_cams, progress=progress)
        if sum(counts.values()) == 0:
            seqs = train_sequences + eval_sequences
            dirs = ", ".join(str(Path(root) / "training" / "image_02" / s) for s in seqs[:3])
            raise ValueError(f"KITTI-ReID: no pedestrian crops in sequences {' '.join(seqs) or '(none)'} (images "
                             f"under {dirs}{' …' if len(seqs) > 3 else ''}; filter {filt or KittiReIDFilter()}): "
                             f"nothing cached")
        if final.exists():  # another process finished the same export first
            shutil.rmtree(tmp, ignore_errors=True)
            return final
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def read_identities(path) -> dict[int, tuple[str, int]]:
    """``identities.csv`` written by :func:`build_kitti_reid` → ``{pid: (seq, track_id)}``."""
    out = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            out[int(row["pid"])] = (row["sequence"], int(row["track_id"]))
    return out
