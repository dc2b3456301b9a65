"""Shared fixtures. LIGGGHTS tests are marked `liggghts`; they are never skipped: a missing engine is a
failure with an install hint (CI installs it in .ci/run)."""
from __future__ import annotations

import shutil

import pytest

from pygrind.config import MillConfig


def require_liggghts() -> None:
    missing = [t for t in ("liggghts", "mpirun") if shutil.which(t) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not found: install with "
                    f"`apt-get install -y --no-install-recommends liggghts` (the LIGGGHTS tests are never skipped)")


@pytest.fixture
def liggghts():
    require_liggghts()


def tiny_config(**sections) -> MillConfig:
    """A condition that runs in well under a minute: coarse feed, short stages, one rank."""
    base = dict(
        name="tiny",
        rock={"top_size_mm": 9.44, "filling_U": 0.5},
        sim={"settle_time_s": 0.15, "stabilization_time_s": 0.05, "record_time_s": 0.1,
             "snapshot_interval_s": 0.05, "thermo_interval_s": 0.01},
        run={"n_procs": 1, "progress": False},
        energy={"mode": "off"},
    )
    for k, v in sections.items():
        base.setdefault(k, {}).update(v) if isinstance(v, dict) else base.__setitem__(k, v)
    return MillConfig().replace(**base)
