"""``reidmot reid calibrate`` counts each crop once: the folder layout (one sub-folder per identity) and the
Market-1501 layout of the same crops give the same counts and the same threshold."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from reidmot.cli import main


def _crops(num_ids=5, per_id=4, seed=0):
    """``{pid: [image…]}``: each identity a colour, each crop that colour with noise."""
    rng = np.random.default_rng(seed)
    out = {}
    for pid in range(1, num_ids + 1):
        colour = rng.integers(30, 225, 3)
        out[pid] = [np.clip(colour + rng.normal(0, 25, (48, 24, 3)), 0, 255).astype(np.uint8) for _ in range(per_id)]
    return out


def _write_layouts(root, crops):
    folder, market = root / "folder", root / "market"
    for pid, images in crops.items():
        for i, im in enumerate(images):
            cam = 1 + (2 * i) // len(images)  # the folder reader's pseudo-cameras: two contiguous halves
            (folder / f"person_{pid:02d}").mkdir(parents=True, exist_ok=True)
            Image.fromarray(im).save(folder / f"person_{pid:02d}" / f"{i:06d}.png")
            (market / "bounding_box_test").mkdir(parents=True, exist_ok=True)
            Image.fromarray(im).save(market / "bounding_box_test" / f"{pid:04d}_c{cam}s1_{i:06d}_00.png")
    return folder, market


@pytest.mark.parametrize("num_ids, per_id", [(2, 1), (5, 4)])
def test_folder_and_market_layouts_of_the_same_crops_agree(tmp_path, capsys, num_ids, per_id):
    folder, market = _write_layouts(tmp_path, _crops(num_ids, max(per_id, 2)))
    records = {}
    for fmt, data in (("folder", folder), ("market", market)):
        out = tmp_path / f"{fmt}.json"
        capsys.readouterr()
        assert main(["reid", "calibrate", "--model", "color_histogram", "--data", str(data), "--format", fmt,
                     "--output", str(out), "--quiet"]) == 0, capsys.readouterr().err
        assert f"on {num_ids * max(per_id, 2)} crops / {num_ids} ids" in capsys.readouterr().out
        records[fmt] = json.loads(out.read_text())
    a, b = records["folder"], records["market"]
    assert a["num_images"] == b["num_images"] == num_ids * max(per_id, 2)
    assert a["num_identities"] == b["num_identities"] == num_ids
    assert a["threshold"] == b["threshold"] and a["same"]["count"] == b["same"]["count"]
    assert a["diff"]["count"] == b["diff"]["count"] == (num_ids * max(per_id, 2)) ** 2 * (num_ids - 1) // num_ids // 2
