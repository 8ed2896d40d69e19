"""A generic "folder of identities" ReID dataset, and the pseudo-camera query/gallery split.

Layout::

    <root>/<identity>/<image>.{jpg,png,…}     one sub-folder per identity (any name), images sorted by name

Camera ids: when an image name is Market-style (``0001_c3s1_…``) its camera is used; otherwise the images of
an identity (sorted by name, i.e. by time for exported tracks) are cut into ``num_pseudo_cams`` contiguous
segments and the segment index (1-based) is the *pseudo-camera*. The Market-1501 protocol drops gallery
entries that share the query's identity and camera, so with real single-camera data (KITTI, a robot's
camera) pseudo-cameras are what keeps temporally distant views of a person as valid positives while
removing the near-duplicate neighbouring frames.

No torch here (see :mod:`reidmot.reid.datasets`).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from reidmot.data.market1501 import MARKET_NAME, ReIDSample, ReIDSplit, list_images, relabel


def assign_pseudo_cameras(samples: list[ReIDSample], num_pseudo_cams: int = 2) -> list[ReIDSample]:
    """Give each identity's samples (in their given order) camera ids ``1…num_pseudo_cams`` by contiguous
    segment.

    An identity with fewer samples than segments gets ids ``1…n`` (one sample per segment).
    """
    if num_pseudo_cams < 1:
        raise ValueError(f"num_pseudo_cams must be >= 1, got {num_pseudo_cams}")
    by_pid: dict[int, list[int]] = defaultdict(list)
    for i, s in enumerate(samples):
        by_pid[s.pid].append(i)
    out = list(samples)
    for idx in by_pid.values():
        n = len(idx)
        for rank, i in enumerate(idx):
            cam = rank * num_pseudo_cams // n + 1
            out[i] = ReIDSample(samples[i].path, samples[i].pid, cam)
    return out


def query_gallery_split(samples: list[ReIDSample], queries_per_camera: int = 1) -> tuple[list, list]:
    """Split evaluation samples into query and gallery.

    For every (identity, camera) pair, up to ``queries_per_camera`` samples (the middle ones of that segment)
    become queries, always leaving at least one of the segment in the gallery (so every query of another
    camera has a positive); the rest go to the gallery. Identities seen by a single camera go to the gallery only (they have
    no valid positive under the protocol and act as distractors).
    """
    groups: dict[int, dict[int, list[ReIDSample]]] = defaultdict(lambda: defaultdict(list))
    for s in samples:
        groups[s.pid][s.camid].append(s)
    query, gallery = [], []
    for pid in sorted(groups):
        cams = groups[pid]
        if len(cams) < 2:
            for c in sorted(cams):
                gallery.extend(cams[c])
            continue
        for c in sorted(cams):
            seg = cams[c]
            k = min(queries_per_camera, len(seg) - 1)  # every segment keeps a gallery view
            mid = len(seg) // 2
            lo = max(0, mid - k // 2)
            qsel = set(range(lo, lo + k))
            for j, s in enumerate(seg):
                (query if j in qsel else gallery).append(s)
    return query, gallery


class ImageFolderReID:
    """Identities as sub-folders of ``root``. Identities are numbered ``1…N`` in sorted folder-name order."""

    def __init__(self, root, num_pseudo_cams: int = 2):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"identity folder root not found: {self.root}")
        self.identity_names = sorted(p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith("."))
        if not self.identity_names:
            raise FileNotFoundError(f"{self.root} has no identity sub-folders (<root>/<identity>/<image>)")
        self.num_pseudo_cams = num_pseudo_cams

    def samples(self) -> list[ReIDSample]:
        """Every image with its identity (1-based, folder order) and camera (from the name or a
        pseudo-camera)."""
        out: list[ReIDSample] = []
        need_pseudo: list[ReIDSample] = []
        for pid, name in enumerate(self.identity_names, 1):
            for p in list_images(self.root / name):
                m = MARKET_NAME.match(p.name)
                if m is not None:
                    out.append(ReIDSample(str(p), pid, int(m.group(2))))
                else:
                    need_pseudo.append(ReIDSample(str(p), pid, 0))
        return out + assign_pseudo_cameras(need_pseudo, self.num_pseudo_cams)

    def split(self, eval_fraction: float = 0.0, queries_per_camera: int = 1) -> ReIDSplit:
        """Training / query / gallery.

        With ``eval_fraction == 0`` every identity is used for training and also split into query/gallery
        (for a quick check on the same data); otherwise the last ``eval_fraction`` of identities (folder
        order) are held out for query/gallery and never trained on.
        """
        if not 0.0 <= eval_fraction < 1.0:
            raise ValueError(f"eval_fraction must be in [0, 1), got {eval_fraction}")
        allsamples = self.samples()
        n_ids = len(self.identity_names)
        n_eval = int(round(n_ids * eval_fraction))
        if eval_fraction > 0:
            n_eval = max(n_eval, 1)
        first_eval = n_ids - n_eval + 1
        train = [s for s in allsamples if s.pid < first_eval] if n_eval else list(allsamples)
        evals = [s for s in allsamples if s.pid >= first_eval] if n_eval else list(allsamples)
        train, _ = relabel(train)
        q, g = query_gallery_split(evals, queries_per_camera)
        return ReIDSplit(train, q, g, name=f"folder:{self.root}")
