"""A truncated or corrupt bag is one line naming the storage file and what is wrong (exit 2), and leaves no results
folder: an MCAP cut in half, a rosbag2 sqlite cut in half, an MCAP with garbage in the middle."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("rosbags")

from reidmot.cli import main  # noqa: E402
from reidmot.data.detections import Detections3D  # noqa: E402
from reidmot.ros import messages as M  # noqa: E402
from reidmot.ros.bag import BagWriter  # noqa: E402


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    d = Detections3D(np.array([[1.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75]]), scores=[5.0], boxes2d=[[500, 100, 540, 200]])
    for storage in ("mcap", "sqlite3"):
        w = BagWriter(root / storage, storage)
        for f in range(200):
            w.write("/dets", M.POINTCLOUD2, M.detections_to_cloud(d, f * 100_000_000), f + 1)
        w.close()
    return root


def _copy(src, dst):
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst, next(p for p in dst.iterdir() if p.suffix in (".mcap", ".db3"))


def _replay(bag, out, capsys):
    capsys.readouterr()
    rc = main(["bag", "run", "--bag", str(bag), "--detections-topic", "/dets", "--set", "box2d_source=detection",
               "--out", str(out)])
    return rc, capsys.readouterr().err.strip()


def test_the_intact_bags_replay(bags, tmp_path, capsys):
    for storage in ("mcap", "sqlite3"):
        rc, err = _replay(bags / storage, tmp_path / storage, capsys)
        assert rc == 0, err
        assert (tmp_path / storage / "data" / "0000.txt").read_text().count("\n") > 150


@pytest.mark.parametrize("storage, damage, what", [
    ("mcap", "half", "File end magic is invalid"),
    ("sqlite3", "half", "database disk image is malformed"),
    ("mcap", "middle", "messages cannot be read ("),
])
def test_a_damaged_bag_is_one_line_naming_the_file(bags, tmp_path, capsys, storage, damage, what):
    bag, data = _copy(bags / storage, tmp_path / "bag")
    if damage == "half":
        os.truncate(data, data.stat().st_size // 2)
    else:  # garbage inside the messages, the file's end intact
        raw = bytearray(data.read_bytes())
        n = len(raw) // 3
        raw[n:n + 3000] = b"\xff" * 3000  # over several messages, their headers included
        data.write_bytes(bytes(raw))
    out = tmp_path / "res"
    rc, err = _replay(bag, out, capsys)
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"{data}: " in err and what in err and "truncated or corrupt" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]  # no results, no partial folder, no lock
