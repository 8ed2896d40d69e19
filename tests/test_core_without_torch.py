"""The core (geometry, data, tracking, eval, pipeline, CLI, demo path) must import without torch."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import sys
for name in ("torch", "torchvision", "onnxruntime", "onnx"):
    sys.modules[name] = None  # any import of these now fails
import reidmot.geometry, reidmot.data, reidmot.tracking, reidmot.eval.kitti, reidmot.online
import reidmot.online.appearance, reidmot.online.demo, reidmot.sim, reidmot.viz
from reidmot.reid.embedder import ColorHistogramEmbedder
from reidmot.cli import build_parser, main
p = build_parser()
assert {"track", "eval", "run", "demo", "sim", "reid", "detect", "study"} <= set(p._subparsers._group_actions[0].choices)
rc = main(["reid"])
assert rc == 2, rc
print("ok")
"""


def test_core_imports_without_torch():
    res = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "ok" in res.stdout
    assert "pip install -e '.[reid]'" in res.stderr
