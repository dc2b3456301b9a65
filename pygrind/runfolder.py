"""The run folder protocol, the bottom layer every engine and reader shares: what a DEM run folder
holds (``pygrind run``, ``pygrind.run``, ``pygrind refdem``), how a run claims and marks it, its
status, and its record, summary.json, as one typed :class:`RunSummary` that both engines write.

:func:`claim_run_dir` is how a run takes its folder: a folder holding anything is refused unless
overwrite (then only pygrind's own outputs are removed, links never followed), and ``run.lock``
marks it while the run goes on; :func:`read_lock` and :func:`check_not_killed` let the next
command recognise a run that was killed before it wrote summary.json (docs/robustness.md).
The folder's view for analysis (config, series, energies, rates) is :class:`pygrind.api.RunFolder`.
"""
from __future__ import annotations

import dataclasses
import fnmatch
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py

from .errors import RunFolderBusy, UserError  # noqa: F401  (RunFolderBusy re-exported)
from .fileio import MAX_LOCK_BYTES, atomic_write_json, output_folder_path, read_json, read_json_object
from .validation import clip, one_line

#: files whose presence makes a folder a run folder
RUN_FILES = ("config.toml", "summary.json", "energy.h5")
SUMMARY_FILE = "summary.json"
ENERGY_FILE = "energy.h5"
#: an explicit particle population (pygrind.grind's regenerated charges): per atom type its diameter,
#: count and whether it is a ball, instead of the condition's feed split
POPULATION_FILE = "population.json"


def load_population(run_dir) -> list | None:
    """The explicit population of a run folder (list of (diameter_m, count, is_ball)), or None."""
    p = Path(run_dir) / POPULATION_FILE
    if not p.exists() and not p.is_symlink():
        return None
    try:
        types = read_json_object(p, "population file")["types"]
        return [(float(t["diameter_m"]), int(t["count"]), bool(t["is_ball"])) for t in types]
    except (KeyError, TypeError, ValueError, OverflowError) as e:
        raise UserError(f"{p}: not a population file ({type(e).__name__}: {one_line(str(e), 80)})") from None


def wall_time_s(summary: dict) -> float:
    """Total wall time (s) of a run from its summary.json: the sum of its ``wall_time_s`` entries
    (LIGGGHTS: settle, stabilize where it is a stage of its own, rotate, extract_after_engine; the
    numpy DEM: run); 0 when it has none."""
    w = summary.get("wall_time_s") or {}
    return float(sum(v for v in w.values() if isinstance(v, (int, float)) and not isinstance(v, bool)))


@dataclass
class RunSummary:
    """summary.json of a DEM run folder: the run's record, written by either engine when the run
    ends (also when it failed or was interrupted), read by every command that uses the run.

    Units are in the key names (SI). `engine` is {"name": "LIGGGHTS" | "refdem", ...} with what that
    engine adds (LIGGGHTS: version, profile, ranks per stage; the numpy DEM: neighbour builds, its
    geometry); `extra` holds any further entry (figures, energy totals, problems met while
    reading), written at the top level of the file beside the fields. Only `status` is required when
    reading: summaries of earlier versions or of tests may lack the rest."""
    status: str                                   # complete | failed | interrupted
    engine: dict = field(default_factory=dict)
    condition: dict = field(default_factory=dict)  # the resolved MillConfig (MillConfig.to_dict)
    counts: dict = field(default_factory=dict)    # n_balls_expected, n_rocks_expected, rock_counts_expected, ...
    critical_speed_rpm: float | None = None
    speed_rpm: float | None = None
    omega_rad_s: float | None = None
    dt_s: float | None = None
    steps: dict = field(default_factory=dict)     # time steps per stage
    durations_s: dict = field(default_factory=dict)  # settle, stabilization, record, energies_counted_from
    wall_time_s: dict = field(default_factory=dict)  # per stage (s)
    mean_power_W_after_stabilization: float | None = None
    mean_torque_Nm_after_stabilization: float | None = None
    mean_ball_speed_m_s_after_stabilization: float | None = None
    mean_rock_speed_m_s_after_stabilization: float | None = None
    energy: dict | None = None                    # energy.h5: events, complete, mode
    energy_balance: dict | None = None            # the energy books (pygrind.energy.analysis)
    files: dict = field(default_factory=dict)     # role -> path in the folder
    code: dict = field(default_factory=dict)      # the code that made the run (pygrind.provenance)
    host: str | None = None
    finished_at: str | None = None
    error: str | None = None                      # why the run failed
    extra: dict = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.status == "complete"

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extra"}
        return {**d, **self.extra}

    @classmethod
    def from_dict(cls, d: dict, source: str = SUMMARY_FILE) -> "RunSummary":
        """A RunSummary of summary.json's content; UserError naming `source` and the entry if it is
        not an object with a string `status`, or an entry is of the wrong kind."""
        if not isinstance(d, dict):
            raise UserError(f"{source}: not a JSON object")
        if not isinstance(d.get("status"), str):
            raise UserError(f"{source}: not a run summary ('status' missing or not a string)")
        kinds = {f.name: f for f in dataclasses.fields(cls) if f.name != "extra"}
        for k, f in kinds.items():
            if k in d and d[k] is not None:
                want = dict if f.default_factory is dict or k in ("energy", "energy_balance") else \
                    (int, float) if "float" in str(f.type) else str if "str" in str(f.type) else object
                if not isinstance(d[k], want) or isinstance(d[k], bool) and want == (int, float):
                    raise UserError(f"{source}: '{k}' is not a {'JSON object' if want is dict else 'number' if want == (int, float) else 'string'}")
        return cls(**{k: v for k, v in d.items() if k in kinds}, extra={k: v for k, v in d.items() if k not in kinds})

    @classmethod
    def read(cls, run_dir) -> "RunSummary":
        """The summary.json of run_dir; UserError if it is missing or not a run summary."""
        f = Path(run_dir) / SUMMARY_FILE
        if not f.exists() and not f.is_symlink():
            raise UserError(f"{f} does not exist: the run did not finish writing its record")
        return cls.from_dict(read_json(f, "run summary"), str(f))

    def write(self, run_dir) -> Path:
        """Write summary.json into run_dir (atomically: a link there is replaced, never followed)."""
        return atomic_write_json(Path(run_dir) / SUMMARY_FILE, self.to_dict(), default=float)


def energy_file_complete(path) -> bool:
    """Whether an energy.h5 exists and says it is complete (its `complete` attribute, which the
    extractor sets when it closes the file after the last frame; pygrind.energy.store)."""
    p = Path(path)
    if not p.is_file() or p.is_symlink():
        return False
    try:
        with h5py.File(p, "r") as f:
            return bool(f.attrs.get("complete", False))
    except (OSError, ValueError, TypeError):
        return False


def run_status(run_dir, require_energy: bool | None = None) -> str:
    """'complete', or why a run folder is not: 'running' or 'killed' (its run.lock names a live or
    a dead pygrind: :func:`read_lock`), 'no-summary', the summary's own status ('interrupted',
    'failed', ...) or 'energy-incomplete' (energy.h5 missing or without its `complete` flag).
    require_energy: whether energy.h5 must be complete; None takes it from the run's condition
    (energy.mode != 'off')."""
    d = Path(run_dir)
    lock = read_lock(d) if d.is_dir() else None
    if lock is not None:
        return lock["state"]
    try:
        s = RunSummary.read(d)
    except (UserError, OSError, UnicodeDecodeError):
        return "no-summary"
    if s.status != "complete":
        return s.status
    if require_energy is None:
        energy = s.condition.get("energy")
        require_energy = (energy.get("mode", "off") if isinstance(energy, dict) else "off") != "off"
    if require_energy and not energy_file_complete(d / ENERGY_FILE):
        return "energy-incomplete"
    return "complete"


# ---------------------------------------------------------------------------- claiming a folder
#: the marker `pygrind run` keeps in its folder while it runs: pid, host, start time.  Its presence
#: after the run means the run was killed (SIGKILL, power loss) before it could write summary.json.
LOCK_FILE = "run.lock"
#: what the sweep writes into a point's folder before it runs `pygrind run --out` there
COMPANION_FILES = frozenset({"profile.toml", "sweep-point.log"})
#: what `pygrind run` (and LIGGGHTS, the extractor and `pygrind rate|energy|replay` on the run)
#: writes into a run folder: the only entries ``--overwrite`` removes
OUTPUT_FILES = frozenset({
    "config.toml", "summary.json", "settle.in", "stabilize.in", "rotate.in", "deck_columns.json", "population.json",
    "log.settle", "log.stabilize", "log.rotate", "log.settle.screen", "log.stabilize.screen", "log.rotate.screen",
    "log.liggghts", "series.csv",
    "energy.h5", "energy.h5.part", "extract.log", LOCK_FILE})
OUTPUT_DIRS = frozenset({"meshes", "post", "figures", "analysis"})
#: what pygrind writes inside each of its folders of a run folder (names or patterns; a folder
#: entry such as post/vtk holds files of the same patterns): ``--overwrite`` removes these, one
#: by one, and refuses a folder that holds anything else
OUTPUT_DIR_FILES = {
    "meshes": ("*.stl",),
    "post": ("*.dump", "*.dump.gz", "*.fifo", "*.bin", "*.restart", "torque.txt", "torque_stabilize.txt", "vtk", "*.vtu", "*.vtk", "*.pvd"),
    "figures": ("*.png",),
    "analysis": ("rate*.json", "replay*.json", "*.png"),
}
#: LIGGGHTS writes restart_forced_liggghts_<step>.data when a signal stops it; atomic writes leave
#: .<name>.<pid>.<token>.part only if the process dies in the middle
OUTPUT_PATTERNS = ("restart_forced_liggghts_*.data", ".*.part")


#: the largest pid a Linux host gives (kernel.pid_max's ceiling); a lock naming another is damaged
PID_MAX = 1 << 22


def pid_alive(pid) -> bool:
    """Whether a process of this host with that pid exists (a lock's owner is still running)."""
    if not isinstance(pid, int) or isinstance(pid, bool) or not 0 < pid <= PID_MAX:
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
        d = read_json(f, "run lock", MAX_LOCK_BYTES)
    except (OSError, UserError):
        d = None
    if not isinstance(d, dict):
        d = {}
    pid = d.get("pid") if isinstance(d.get("pid"), int) and not isinstance(d.get("pid"), bool) else None
    host, started = (clip(v) if isinstance(v, str) else None for v in (d.get("host"), d.get("started_at")))
    alive = pid_alive(pid) if host == socket.gethostname() else host is not None
    return {"pid": pid, "host": host, "started_at": started, "state": "running" if alive else "killed"}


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
    return name in OUTPUT_FILES or name in OUTPUT_DIRS or any(fnmatch.fnmatch(name, pat) for pat in OUTPUT_PATTERNS)


def _own_entries(folder: Path, entries: list[str]) -> tuple[list[Path], list[str]]:
    """The paths of pygrind's outputs among a run folder's entries, files before the folders that
    hold them (what --overwrite removes, in order), and the entries that are not pygrind's (relative
    names, e.g. 'figures/notes.txt')."""
    own, foreign = [], []
    for e in entries:
        q = folder / e
        if not _is_output(e):
            foreign.append(e)
        elif e in OUTPUT_DIRS and q.is_dir() and not q.is_symlink():
            inner, bad = _own_inside(q, OUTPUT_DIR_FILES[e], e)
            own += inner
            foreign += bad
            own.append(q)
        else:
            own.append(q)
    return own, foreign


def _own_inside(d: Path, patterns: tuple[str, ...], rel: str) -> tuple[list[Path], list[str]]:
    """_own_entries inside one of pygrind's folders: entries matching patterns (a real folder among
    them searched the same way); links are pygrind's to remove, never followed."""
    own, foreign = [], []
    for e in sorted(os.listdir(d)):
        q = d / e
        if not any(fnmatch.fnmatch(e, pat) for pat in patterns):
            foreign.append(f"{rel}/{e}")
        elif q.is_dir() and not q.is_symlink():
            inner, bad = _own_inside(q, patterns, f"{rel}/{e}")
            own += inner + [q]
            foreign += bad
        else:
            own.append(q)
    return own, foreign


def _remove(paths: list[Path]) -> None:
    """Remove pygrind's own outputs by name: files and links unlinked, folders (emptied before)
    removed with rmdir, which never deletes what is still in them."""
    for q in paths:
        if q.is_dir() and not q.is_symlink():
            q.rmdir()
        else:
            q.unlink(missing_ok=True)


def _describe(p: Path, entries: list[str], lock: dict | None) -> str:
    """What a non-empty folder holds, for the refusal: a killed run, a run folder and its status,
    or its first entries."""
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
    always refused (RunFolderBusy), and so is an empty path or a symbolic link at path."""
    import socket
    import time
    p = output_folder_path(path, "--out", "a run is written only into a real folder")
    if p.is_dir():
        lock = read_lock(p)
        if lock is not None and lock["state"] == "running":
            raise RunFolderBusy(killed_message(p, lock))
        entries = [e for e in os.listdir(p) if e not in COMPANION_FILES]
        if entries and not overwrite:
            raise UserError(f"--out {p} already holds {_describe(p, entries, lock)}; choose another --out, or "
                            f"--overwrite to remove pygrind's outputs from it first")
        own, foreign = _own_entries(p, entries)
        if foreign:
            raise UserError(f"--out {p} holds files pygrind did not write ({', '.join(sorted(foreign)[:4])}"
                            f"{', ...' if len(foreign) > 4 else ''}); --overwrite removes only pygrind's "
                            f"outputs: move them away or choose another --out")
        _remove(own)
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


def clear_run_dir(path) -> None:
    """Remove pygrind's own outputs from a run folder (:func:`claim_run_dir` with overwrite, then
    :func:`release_run_dir`), so that an unfinished run can be redone in it."""
    claim_run_dir(path, overwrite=True)
    release_run_dir(path)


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
