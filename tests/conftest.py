"""Test set-up: every kernel test takes the ``device`` fixture, run on ``cpu`` and on ``cuda:0`` if present."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from spcwarp.core.runtime import devices, init

init()

_DEVICES = ["cpu"] + (["cuda:0"] if "cuda:0" in devices() else [])
if os.environ.get("SPCWARP_TEST_DEVICES"):
    _DEVICES = [d for d in os.environ["SPCWARP_TEST_DEVICES"].split(",") if d]

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(params=_DEVICES)
def device(request) -> str:
    """A Warp device name: ``"cpu"`` always, ``"cuda:0"`` when Warp sees a GPU."""
    return request.param


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The ``../shared/data`` folder of real shape models; tests needing it skip when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} not present")
    return SHARED_DATA
