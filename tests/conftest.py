"""Shared fixtures. Real data comes from ``../shared/data`` (or ``$REIDMOT_SHARED_DATA``)."""

from __future__ import annotations

import pytest

from reidmot.data.shared import shared_data_dir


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
