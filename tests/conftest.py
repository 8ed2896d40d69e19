"""Shared fixtures. Real data comes from ``../shared/data`` (or ``$REIDMOT_SHARED_DATA``)."""

from __future__ import annotations

import pytest

from reidmot.data.shared import shared_data_dir


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """One intra-op torch thread for the whole run, where torch is installed: much faster than two on a shared
    2-core machine (no OpenMP spin-waiting between the two test workers). Restored afterwards."""
    try:
        import torch
    except ImportError:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True, scope="session")
def _private_reidmot_cache(tmp_path_factory):
    """ONNX exports that the embedder caches (``$REIDMOT_CACHE_DIR``) go to a session folder, not ~/.cache."""
    import os

    old = os.environ.get("REIDMOT_CACHE_DIR")
    os.environ["REIDMOT_CACHE_DIR"] = str(tmp_path_factory.mktemp("reidmot_cache"))
    yield
    if old is None:
        os.environ.pop("REIDMOT_CACHE_DIR", None)
    else:
        os.environ["REIDMOT_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def shared_data():
    """The real reference data folder; tests using it are skipped when it is absent."""
    d = shared_data_dir()
    if d is None:
        pytest.skip("real data not available (../shared/data or $REIDMOT_SHARED_DATA)")
    return d


@pytest.fixture(scope="session")
def kitti_root(shared_data):
    return shared_data / "kitti" / "tracking"
