"""A DEM run folder (``pygrind run``, ``pygrind.run``, ``pygrind refdem``) opened for analysis.

:class:`RunFolder` reads what the run wrote, each file when first asked for: the condition
(config.toml), summary.json, the thermo series (series.csv), the collision energies (energy.h5)
and the per-rock collision histories drawn from them.  Nothing in the folder is modified.

:func:`claim_run_dir` is how a run takes its folder: a folder holding anything is refused unless
overwrite (then only pygrind's own outputs are removed, links never followed), and ``run.lock``
marks it while the run goes on; :func:`read_lock` and :func:`check_not_killed` let the next
command recognise a run that was killed before it wrote summary.json (docs/robustness.md).
"""
from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import pandas as pd

from .errors import RunFolderBusy, UserError  # noqa: F401  (RunFolderBusy re-exported)

RUN_FILES = ("config.toml", "summary.json", "energy.h5")


def wall_time_s(summary: dict) -> float:
    """Total wall time (s) of a run from its summary.json: the sum of its ``wall_time_s`` entries
    (LIGGGHTS: settle, rotate, extract_after_engine; the numpy DEM: run); 0 when it has none."""
    w = summary.get("wall_time_s") or {}
    return float(sum(v for v in w.values() if isinstance(v, (int, float)) and not isinstance(v, bool)))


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


# ---------------------------------------------------------------------------- claiming a folder
#: the marker `pygrind run` keeps in its folder while it runs: pid, host, start time.  Its presence
#: after the run means the run was killed (SIGKILL, power loss) before it could write summary.json.
LOCK_FILE = "run.lock"
#: what the sweep writes into a point's folder before it runs `pygrind run --out` there
COMPANION_FILES = frozenset({"profile.toml", "sweep-point.log", ".sweep-lock.json"})
#: what `pygrind run` (and LIGGGHTS, the extractor and `pygrind rate|energy|replay` on the run)
#: writes into a run folder: the only entries ``--overwrite`` removes
OUTPUT_FILES = frozenset({
    "config.toml", "summary.json", "settle.in", "rotate.in", "deck_columns.json", "population.json",
    "log.settle", "log.rotate", "log.settle.screen", "log.rotate.screen", "log.liggghts", "series.csv",
    "energy.h5", "energy.h5.part", "extract.log", LOCK_FILE})
OUTPUT_DIRS = frozenset({"meshes", "post", "figures", "analysis"})
#: LIGGGHTS writes restart_forced_liggghts_<step>.data when a signal stops it; atomic writes leave
#: .<name>.<pid>.<token>.part only if the process dies in the middle
OUTPUT_PATTERNS = ("restart_forced_liggghts_*.data", ".*.part")


def pid_alive(pid) -> bool:
    """Whether a process of this host with that pid exists (a lock's owner is still running)."""
    import os
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def read_lock(path) -> dict | None:
    """The run.lock of a folder ({"pid", "host", "started_at", "state": 'running'|'killed'}), None
    if there is none.  A lock of this host whose pid is gone is 'killed'; one of another host is
    taken as 'running' (its process cannot be checked from here)."""
    import socket
    f = Path(path) / LOCK_FILE
    if not f.is_file() or f.is_symlink():
        return None
    try:
        d = json.loads(f.read_text(errors="replace")[:10000])
    except (OSError, json.JSONDecodeError):
        d = None
    if not isinstance(d, dict):
        return {"pid": None, "host": None, "started_at": None, "state": "killed"}
    same_host = d.get("host") == socket.gethostname()
    alive = pid_alive(d.get("pid")) if same_host else True
    return {**d, "state": "running" if alive else "killed"}


def killed_message(path, lock: dict) -> str:
    """One line saying a folder's run was killed (or still runs), for readers of the folder."""
    who = f"pygrind pid {lock.get('pid')}" + (f" on {lock['host']}" if lock.get("host") else "")
    since = f", started {lock['started_at']}" if lock.get("started_at") else ""
    if lock["state"] == "running":
        return f"{path} is in use: a run is going on in it ({who}{since}); wait for it or stop it"
    return (f"{path} holds a killed run: {who}{since} died before writing summary.json (SIGKILL or a "
            f"crash); its results are incomplete. Re-run it with `pygrind run --overwrite --out {path}`")


def check_not_killed(path) -> None:
    """UserError if the folder holds a run that is going on or was killed (:func:`read_lock`)."""
    p = Path(path)
    lock = read_lock(p if p.is_dir() else p.parent)
    if lock is not None:
        raise (RunFolderBusy if lock["state"] == "running" else UserError)(killed_message(p, lock))


def _is_output(name: str) -> bool:
    import fnmatch
    return name in OUTPUT_FILES or name in OUTPUT_DIRS or any(fnmatch.fnmatch(name, pat) for pat in OUTPUT_PATTERNS)


def _describe(p: Path, entries: list[str], lock: dict | None) -> str:
    """What a non-empty folder holds, for the refusal: a killed run, a run folder and its status,
    or its first entries."""
    from .engine.results import run_status
    if lock is not None:
        return f"a killed run (pygrind pid {lock.get('pid')} died before it finished)"
    if "config.toml" in entries or "summary.json" in entries:
        return f"a run folder (status: {run_status(p)})"
    return (f"{len(entries)} entr{'y' if len(entries) == 1 else 'ies'} ({', '.join(sorted(entries)[:4])}"
            f"{', ...' if len(entries) > 4 else ''})")


def claim_run_dir(path, overwrite: bool = False) -> Path:
    """Make ``path`` the folder of a new run and mark it with run.lock (removed by
    :func:`release_run_dir`).

    A folder that holds anything (besides the sweep's COMPANION_FILES) is refused with a one-line
    UserError, so a new run never mixes with or replaces an old one, unless ``overwrite``: then
    pygrind's own outputs (OUTPUT_FILES, OUTPUT_DIRS, OUTPUT_PATTERNS) are removed first.  Symbolic
    links among them are removed, never followed; a folder holding anything else is refused even
    with ``overwrite`` (nothing pygrind did not write is deleted).  A folder in use by a live run is
    always refused (RunFolderBusy)."""
    import os
    import shutil
    import socket
    import time
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"--out {p} is a file, not a folder")
    if p.is_dir():
        lock = read_lock(p)
        if lock is not None and lock["state"] == "running":
            raise RunFolderBusy(killed_message(p, lock))
        entries = [e for e in os.listdir(p) if e not in COMPANION_FILES]
        if entries and not overwrite:
            raise UserError(f"--out {p} already holds {_describe(p, entries, lock)}; choose another --out, or "
                            f"--overwrite to remove pygrind's outputs from it first")
        foreign = [e for e in entries if not _is_output(e)]
        if foreign:
            raise UserError(f"--out {p} holds files pygrind did not write ({', '.join(sorted(foreign)[:4])}"
                            f"{', ...' if len(foreign) > 4 else ''}); --overwrite removes only pygrind's "
                            f"outputs: move them away or choose another --out")
        for e in entries:
            q = p / e
            if q.is_symlink() or not q.is_dir():
                q.unlink()
            else:
                shutil.rmtree(q)
    p.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                       "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    try:        # O_EXCL: of two runs claiming one folder at once, only one gets it
        fd = os.open(p / LOCK_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
    except FileExistsError:
        raise RunFolderBusy(killed_message(p, read_lock(p) or {"state": "running"})) from None
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return p


def release_run_dir(path) -> None:
    """Remove the run.lock :func:`claim_run_dir` wrote (after summary.json is written)."""
    (Path(path) / LOCK_FILE).unlink(missing_ok=True)


def safe_subdir(parent, name: str, create: bool = True) -> Path:
    """parent/name created (with create) as a folder; a UserError if it is a symbolic link (or a
    file), so that outputs meant for a run folder are never written through a link to elsewhere."""
    d = Path(parent) / name
    if d.is_symlink():
        raise UserError(f"{d} is a symbolic link; pygrind writes only into real folders of the run "
                        f"(remove the link)")
    if d.exists() and not d.is_dir():
        raise UserError(f"{d} is a file, not a folder")
    if create:
        d.mkdir(parents=True, exist_ok=True)
    return d
