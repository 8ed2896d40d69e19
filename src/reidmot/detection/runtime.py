"""PointPillars' whole network (pillar feature net + scatter + 2D backbone + head) on other CPU runtimes.

:func:`export_onnx` writes the network of a :class:`~reidmot.detection.pointpillars.PointPillars` in eval
mode as one ONNX graph with a dynamic number of pillars:

* inputs ``points (P, S, C)`` float32 (the zero-padded pillars of :func:`~reidmot.detection.pillars.pillarize`),
  ``num_points (P,)`` int64, ``coords (P, 4)`` int64 ``(batch, z, y, x)``;
* outputs ``cls (1, N, classes)``, ``box (1, N, 7)``, ``dir (1, N, bins)`` — exactly what
  ``PointPillars.forward`` returns for one scan (``N`` anchors).

The pillar feature net is the dense formulation (``PillarVFE._forward_dense``: every padded slot goes
through the PFN and the max), which equals the packed one used by the PyTorch path in eval mode. Box
decoding and post-processing stay in PyTorch/NumPy (shared by every backend).

Backends (:class:`NetworkRunner`): ``"torch"`` (the module itself), ``"onnxruntime"`` and ``"openvino"``
(the ``reidmot[openvino]`` extra). Each is a callable ``runner(pillars) -> (cls, box, dir)`` tensors.
"""

from __future__ import annotations

import io
import os
import tempfile
import warnings

import numpy as np
import torch
from torch import nn

from reidmot.detection.pillars import Pillars
from reidmot.detection.pointpillars import PointPillars

BACKENDS = ("torch", "onnxruntime", "openvino")
INPUTS = ("points", "num_points", "coords")
OUTPUTS = ("cls", "box", "dir")


class _WholeNetwork(nn.Module):
    """``PointPillars.forward`` for one scan with plain tensor inputs (the dense pillar feature net)."""

    def __init__(self, model: PointPillars):
        super().__init__()
        self.model = model

    def forward(self, points: torch.Tensor, num_points: torch.Tensor, coords: torch.Tensor):
        m = self.model
        feats = m.vfe._forward_dense(Pillars(points, num_points, coords))
        gx, gy, _ = m.cfg.grid_size
        # scatter_to_bev for one scan, as a row scatter (one ONNX ScatterND): cell y·nx + x ← its pillar
        canvas = feats.new_zeros((gy * gx, feats.shape[1]))
        canvas[coords[:, 2] * gx + coords[:, 3]] = feats
        bev = canvas.t().reshape(1, feats.shape[1], gy, gx)
        return m.dense_head(m.backbone_2d(bev))


def traced_onnx_graph(module, model: PointPillars, opset: int = 17, output_names=OUTPUTS) -> bytes:
    """``module`` (a wrapper of ``model``'s network taking ``(points, num_points, coords)``, returning
    ``output_names``) exported to ONNX with the pillar axis dynamic, ``model`` in eval mode while tracing (its
    mode restored afterwards)."""
    was_training = model.training
    model.eval()
    cfg = model.cfg
    s, c = cfg.max_points_per_pillar, cfg.num_point_features
    dummy = (torch.rand(8, s, c), torch.full((8,), s, dtype=torch.long),
             torch.stack([torch.zeros(8, dtype=torch.long), torch.zeros(8, dtype=torch.long),
                          torch.arange(8), torch.arange(8)], dim=1))
    buf = io.BytesIO()
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation and folding notes
            torch.onnx.export(module, dummy, buf, input_names=list(INPUTS), output_names=list(output_names),
                              dynamic_axes={k: {0: "pillars"} for k in INPUTS}, opset_version=opset, dynamo=False)
    finally:
        model.train(was_training)
    return buf.getvalue()


def export_onnx(model: PointPillars, path=None, opset: int = 17) -> bytes:
    """The ONNX graph of ``model``'s whole network (module docstring); also written to ``path`` if given."""
    data = traced_onnx_graph(_WholeNetwork(model), model, opset)
    if path is not None:
        from reidmot.data.atomic import atomic_write_bytes

        atomic_write_bytes(path, data)
    return data


def _feeds(pillars: Pillars) -> dict[str, np.ndarray]:
    return {
        "points": np.ascontiguousarray(pillars.points.detach().cpu().numpy(), dtype=np.float32),
        "num_points": np.ascontiguousarray(pillars.num_points.detach().cpu().numpy(), dtype=np.int64),
        "coords": np.ascontiguousarray(pillars.coords.detach().cpu().numpy(), dtype=np.int64),
    }


class NetworkRunner:
    """Runs the whole network of ``model`` with ``backend`` (``"torch"``, ``"onnxruntime"``, ``"openvino"``).

    Args:
        threads: CPU threads of the runtime (``None``: torch's current ``torch.get_num_threads()``).
        onnx: an already exported graph (``bytes``) to reuse; exported from ``model`` otherwise.

    The ONNX-based backends hold a snapshot of the weights taken at construction: build a new runner after
    changing the model.
    """

    def __init__(self, model: PointPillars, backend: str = "torch", threads: int | None = None,
                 onnx: bytes | None = None):
        if backend not in BACKENDS:
            raise ValueError(f"detector backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self.model = model
        self.threads = int(threads) if threads else torch.get_num_threads()
        self._run = None
        if backend == "torch":
            return
        graph = onnx if onnx is not None else export_onnx(model)
        if backend == "onnxruntime":
            self._run = self._onnxruntime(graph)
        else:
            self._run = self._openvino(graph)

    def _onnxruntime(self, graph: bytes):
        try:
            import onnxruntime as ort
        except ImportError as err:
            raise ImportError("detector backend 'onnxruntime' needs onnxruntime: pip install 'reidmot[reid]'") from err
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = self.threads
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        session = ort.InferenceSession(graph, sess_options=opts, providers=["CPUExecutionProvider"])

        def run(feeds):
            return session.run(list(OUTPUTS), feeds)

        return run

    def _openvino(self, graph: bytes):
        try:
            import openvino as ov
        except ImportError as err:
            raise ImportError("detector backend 'openvino' needs OpenVINO: pip install 'reidmot[openvino]'") from err
        core = ov.Core()
        with tempfile.TemporaryDirectory() as tmp:  # OpenVINO reads ONNX from a file
            path = os.path.join(tmp, "pointpillars.onnx")
            with open(path, "wb") as fh:
                fh.write(graph)
            ov_model = core.read_model(path)
        config = {"INFERENCE_NUM_THREADS": self.threads, "INFERENCE_PRECISION_HINT": "f32",
                  "PERFORMANCE_HINT": "LATENCY"}
        compiled = core.compile_model(ov_model, "CPU", config)
        request = compiled.create_infer_request()
        outputs = [compiled.output(name) for name in OUTPUTS]

        def run(feeds):
            res = request.infer(feeds)
            return [res[o] for o in outputs]

        return run

    def __call__(self, pillars: Pillars):
        """``(cls, box, dir)`` tensors for one scan, as ``PointPillars.forward(pillars, batch_size=1)``."""
        if self._run is None:
            return self.model(pillars, batch_size=1)
        outs = self._run(_feeds(pillars))
        return tuple(torch.from_numpy(np.asarray(o)) for o in outs)
