"""Market-1501 in its standard layout, and the :class:`ReIDSample` index shared by every ReID dataset.

Layout (``root`` is the folder holding the three image folders)::

    <root>/bounding_box_train/0002_c1s1_000451_03.jpg   training images (751 ids)
    <root>/bounding_box_test/ …                          gallery (750 ids + junk -1 + distractors 0000)
    <root>/query/ …                                      queries (750 ids)

File names are ``PPPP_cCsS_FFFFFF_BB.jpg``: identity ``PPPP`` (``-1`` = junk, ``0000`` = distractor), camera
``C`` (1…6 in Market-1501), sequence ``S``, frame ``FFFFFF``, box index ``BB``. The simulator writes the
same layout (any camera count and number of digits), so it is read by this module too. Junk images are
kept in the gallery index with identity ``-1`` and are removed at evaluation time
(:mod:`reidmot.eval.reid_metrics`), exactly like the benchmark's code; they are never used for training.

No torch here: the torch ``Dataset`` wrapper lives in :mod:`reidmot.reid.datasets`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from reidmot.data.errors import DataFormatError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
# identity, camera, then anything (sequence/frame/box); identity may be -1
MARKET_NAME = re.compile(r"^(-1|\d+)_c(\d+)(?:s(\d+))?[_.]")


@dataclass(frozen=True)
class ReIDSample:
    """One image crop of a ReID dataset: file path, identity label and camera id."""

    path: str
    pid: int
    camid: int


@dataclass
class ReIDSplit:
    """A dataset: training samples (pids relabelled 0…C-1), query and gallery samples (original pids)."""

    train: list[ReIDSample]
    query: list[ReIDSample]
    gallery: list[ReIDSample]
    name: str = ""

    @property
    def num_train_pids(self) -> int:
        return len({s.pid for s in self.train})

    def summary(self) -> str:
        def ids(xs):
            return len({s.pid for s in xs})

        return (
            f"{self.name or 'dataset'}: train {len(self.train)} images / {ids(self.train)} ids, "
            f"query {len(self.query)} / {ids(self.query)}, gallery {len(self.gallery)} / {ids(self.gallery)}"
        )


def parse_market_name(path) -> tuple[int, int]:
    """``(pid, camid)`` from a Market-style file name; raises :class:`DataFormatError` when malformed."""
    name = Path(path).name
    m = MARKET_NAME.match(name)
    if m is None:
        raise DataFormatError(path, None, "file name", "expected a Market-1501 name like '0001_c1s1_000151_01.jpg'")
    return int(m.group(1)), int(m.group(2))


def list_images(folder) -> list[Path]:
    """Image files directly inside ``folder``, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"image folder not found: {folder}")
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("."))


def read_market_folder(folder, drop_junk: bool = False, drop_distractors: bool = False) -> list[ReIDSample]:
    """All crops of one Market-style folder as :class:`ReIDSample` (original identities and cameras)."""
    out = []
    for p in list_images(folder):
        pid, camid = parse_market_name(p)
        if pid == -1 and drop_junk:
            continue
        if pid == 0 and drop_distractors:
            continue
        out.append(ReIDSample(str(p), pid, camid))
    return out


def relabel(samples: list[ReIDSample]) -> tuple[list[ReIDSample], dict[int, int]]:
    """Relabel identities to ``0…C-1`` in sorted order (for the classifier); returns the mapping too."""
    mapping = {pid: i for i, pid in enumerate(sorted({s.pid for s in samples}))}
    return [ReIDSample(s.path, mapping[s.pid], s.camid) for s in samples], mapping


class Market1501:
    """The Market-1501 dataset (or any folder in its layout, e.g. the simulator's crops).

    ``Market1501(root).split()`` gives training samples with junk and distractors dropped and identities
    relabelled ``0…C-1``; query and gallery keep the original ids, with ``-1`` / ``0`` left in the gallery for
    the evaluation protocol. Missing query/gallery folders give empty lists (a train-only export is fine).
    """

    TRAIN_DIR = "bounding_box_train"
    GALLERY_DIR = "bounding_box_test"
    QUERY_DIR = "query"

    def __init__(self, root):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"Market-1501 root not found: {self.root}")
        if not any((self.root / d).is_dir() for d in (self.TRAIN_DIR, self.GALLERY_DIR, self.QUERY_DIR)):
            raise FileNotFoundError(
                f"{self.root} has none of {self.TRAIN_DIR}/, {self.GALLERY_DIR}/, {self.QUERY_DIR}/ (Market-1501 layout)"
            )

    def _folder(self, name: str, **kw) -> list[ReIDSample]:
        d = self.root / name
        return read_market_folder(d, **kw) if d.is_dir() else []

    def train(self) -> list[ReIDSample]:
        samples, _ = relabel(self._folder(self.TRAIN_DIR, drop_junk=True, drop_distractors=True))
        return samples

    def query(self) -> list[ReIDSample]:
        return self._folder(self.QUERY_DIR, drop_junk=True, drop_distractors=True)

    def gallery(self) -> list[ReIDSample]:
        return self._folder(self.GALLERY_DIR)

    def split(self) -> ReIDSplit:
        return ReIDSplit(self.train(), self.query(), self.gallery(), name=f"market1501:{self.root}")
