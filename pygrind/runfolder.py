"""A DEM run folder (``pygrind run``, ``pygrind.run``, ``pygrind refdem``) opened for analysis.

:class:`RunFolder` reads what the run wrote, each file when first asked for: the condition
(config.toml), summary.json, the thermo series (series.csv), the collision energies (energy.h5)
and the per-rock collision histories drawn from them.  Nothing in the folder is modified.
"""
from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import pandas as pd

from .errors import UserError

RUN_FILES = ("config.toml", "summary.json", "energy.h5")


class RunFolder:
    """One run folder.  ``RunFolder(path)`` raises a UserError if ``path`` is not a run folder (none
    of config.toml, summary.json, energy.h5 in it)."""

    def __init__(self, path):
        p = Path(path)
        if not p.is_dir():
            raise UserError(f"run folder {p} does not exist" if not p.exists() else f"{p} is a file, not a run folder")
        if not any((p / f).exists() for f in RUN_FILES):
            raise UserError(f"{p} is not a run folder: none of {', '.join(RUN_FILES)} in it "
                            f"(make one with pygrind.run or `pygrind run`)")
        self.path = p

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def __fspath__(self) -> str:
        return str(self.path)

    def _need(self, name: str) -> Path:
        f = self.path / name
        if not f.exists():
            raise UserError(f"{f} does not exist: the run did not write it (status: {self.status})")
        return f

    @cached_property
    def config(self):
        """The run's condition (MillConfig) from config.toml."""
        from .config import load_config
        return load_config(self._need("config.toml"))

    @cached_property
    def summary(self) -> dict:
        """summary.json: status, counts, durations, power draw, energy events, files."""
        f = self._need("summary.json")
        try:
            return json.loads(f.read_text())
        except json.JSONDecodeError as e:
            raise UserError(f"{f}: not valid JSON ({e})") from None

    @cached_property
    def series(self) -> pd.DataFrame:
        """The thermo series (series.csv): time, stage, speeds, torque, power, kinetic energy."""
        return pd.read_csv(self._need("series.csv"))

    @property
    def status(self) -> str:
        """'complete', or why not: 'no-summary', 'interrupted', 'failed', 'energy-incomplete', ..."""
        from .engine.results import run_status
        return run_status(self.path)

    @property
    def complete(self) -> bool:
        """The run finished, and so did its energy.h5 if the condition records energies."""
        return self.status == "complete"

    def energy(self):
        """The collision-energy data (EnergyData: particles, events, attrs) of energy.h5."""
        from .breakage.histories import load_run_energy
        return load_run_energy(self.path)

    def histories(self, basis: str = "total", wall_share: float | None = None):
        """Per-rock collision histories (breakage.Histories) of the recorded window; basis 'total' or
        'normal' energy, wall_share the rock's share of rock-wall contacts (None: as extracted)."""
        from .breakage.histories import histories_from_energy
        return histories_from_energy(self.energy(), basis, wall_share)

    def rate(self, material=None, **kw):
        """``pygrind.rate`` of this run (see :func:`pygrind.breakage.report.analyse_rate`)."""
        from .breakage.report import analyse_rate
        return analyse_rate(self, material, **kw)
