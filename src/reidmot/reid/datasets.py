"""Torch ``Dataset`` wrappers over the (torch-free) ReID indexes of :mod:`reidmot.data`, and dataset resolution.

:func:`load_reid_split` turns a path and a format into a :class:`~reidmot.data.market1501.ReIDSplit`:

* ``market`` — Market-1501 layout (also the simulator's and KITTI-ReID's exported crops);
* ``folder`` — one sub-folder per identity (:class:`~reidmot.data.image_folder.ImageFolderReID`);
* ``kitti`` — a KITTI tracking root: KITTI-ReID crops are cut (3D boxes projected through ``P2``) and written
  in the Market layout to ``cache_dir/kitti-reid-<key>/`` first (:func:`~reidmot.data.kitti_reid.cached_kitti_reid`),
  with the given training and evaluation sequences; the key hashes every input (sequences, label/calibration
  contents, image files, filter and crop settings), so a cache is only reused for the same inputs.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from reidmot.data.image_folder import ImageFolderReID
from reidmot.data.kitti_reid import KittiReIDFilter, cached_kitti_reid, read_image_rgb
from reidmot.data.market1501 import Market1501, ReIDSample, ReIDSplit

DATA_FORMATS = ("market", "folder", "kitti")


class ReIDImageDataset(Dataset):
    """Images of ``samples`` → ``(tensor (3, H, W), label, camid)``.

    Keys are sample indices, or ``(index, draw_id)`` pairs from :class:`~reidmot.reid.samplers.PKBatchSampler`:
    the augmentation of a draw is seeded by ``(seed, epoch, draw_id)``.
    """

    def __init__(self, samples: list[ReIDSample], transform, seed: int = 0):
        self.samples = list(samples)
        self.transform = transform
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, key):
        idx, draw = key if isinstance(key, tuple) else (key, key)
        s = self.samples[idx]
        rng = np.random.default_rng([self.seed, self.epoch, int(draw)])
        img = read_image_rgb(s.path)
        x = self.transform(img, rng)
        return torch.from_numpy(np.ascontiguousarray(x)), s.pid, s.camid


def load_reid_split(
    path,
    fmt: str = "market",
    cache_dir=None,
    train_sequences=(),
    eval_sequences=(),
    eval_fraction: float = 0.0,
    kitti_filter: KittiReIDFilter | None = None,
    num_pseudo_cams: int = 2,
    progress: bool = True,
) -> ReIDSplit:
    """Resolve a dataset path + format to a split (see the module doc)."""
    if fmt not in DATA_FORMATS:
        raise ValueError(f"unknown data format {fmt!r}; choose from {', '.join(DATA_FORMATS)}")
    if fmt == "market":
        return Market1501(path).split()
    if fmt == "folder":
        return ImageFolderReID(path, num_pseudo_cams=num_pseudo_cams).split(eval_fraction=eval_fraction)
    if cache_dir is None:
        raise ValueError("format 'kitti' needs a cache folder for the cut crops (--kitti-cache)")
    cache = cached_kitti_reid(path, cache_dir, train_sequences, eval_sequences, filt=kitti_filter,
                              num_pseudo_cams=num_pseudo_cams, progress=progress)
    return Market1501(cache).split()
