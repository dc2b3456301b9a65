"""Shared fixtures. LIGGGHTS tests are marked `liggghts`. Without the engine they are skipped, unless
PYGRIND_REQUIRE_LIGGGHTS=1 (set by scripts/test.sh and CI): then a missing engine is a failure with an
install hint. Every test sees a clean LIGGGHTS profile: no user profile file, no PYGRIND_* machine
settings from the caller's environment."""
from __future__ import annotations

import os
import shutil

import pytest

from pygrind.config import MillConfig
from pygrind.engine.profile import ENV_FIELDS, PROFILE_ENV, LiggghtsProfile

#: the machine settings of the tests' LIGGGHTS runs: one rank, no progress bars
TINY_PROFILE = LiggghtsProfile(n_ranks=1, progress=False)
REQUIRE_ENV = "PYGRIND_REQUIRE_LIGGGHTS"


def require_liggghts() -> None:
    missing = [t for t in ("liggghts", "mpirun") if shutil.which(t) is None]
    if not missing:
        return
    if os.environ.get(REQUIRE_ENV) == "1":
        pytest.fail(f"{', '.join(missing)} not found ({REQUIRE_ENV}=1): install with "
                    f"`apt-get install -y --no-install-recommends liggghts`")
    pytest.skip(f"LIGGGHTS not found ({', '.join(missing)} missing); set {REQUIRE_ENV}=1 to make this a failure")


@pytest.fixture
def liggghts():
    require_liggghts()


@pytest.fixture(autouse=True)
def _clean_profile_env(monkeypatch, tmp_path_factory):
    """No user profile file and no PYGRIND_* machine settings leak into a test (or its subprocesses)."""
    for var in (PROFILE_ENV, *ENV_FIELDS):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("config-home")))


def tiny_config(**sections) -> MillConfig:
    """A condition that runs in well under a minute: coarse feed, short stages (run it with
    TINY_PROFILE: one rank)."""
    base = dict(
        name="tiny",
        rock={"top_size_mm": 9.44, "filling_U": 0.5},
        sim={"settle_time_s": 0.15, "stabilization_time_s": 0.05, "record_time_s": 0.1,
             "snapshot_interval_s": 0.05, "thermo_interval_s": 0.01},
        energy={"mode": "off"},
    )
    for k, v in sections.items():
        base.setdefault(k, {}).update(v) if isinstance(v, dict) else base.__setitem__(k, v)
    return MillConfig().replace(**base)
