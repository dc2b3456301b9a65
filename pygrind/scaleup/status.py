"""A sweep's state: each point's status from its run folder, the sweep folder, the status file.

Sweep folder::

    sweep.toml  sweep.json              the sweep file as given; status of every point (atomic writes)
    conditions/NAME.toml                resolved condition of every point
    points/NAME/                        the run folder (`pygrind run ... --out points/NAME`)
    points/NAME.failed-N/               earlier incomplete attempts, moved aside (never deleted)
    lock/run.lock                       held while a point is started or sweep.json is written
    jobs/                               --emit-jobs / --submit: commands.txt, points.txt,
                                        sweep_array.sbatch, submissions.json, logs/ (pygrind.scaleup.jobs)
    scaleup/                            `pygrind scaleup`: the table and its figures

One lock protocol, the run folder's (:func:`pygrind.runfolder.claim_run_dir`, ``read_lock``): a point
being run is marked by the ``run.lock`` its own ``pygrind run`` keeps in points/NAME (a live owner:
'running'; a dead one: 'killed').  The sweep folder's ``lock/`` is claimed the same way by whoever
starts a point (from checking its status to its run holding run.lock) or rewrites sweep.json, so two
sweeps on one folder (two terminals, a local run beside cluster jobs) never start the same point.

A point is complete iff its summary.json says "complete" and (energy.mode != "off") its energy.h5
has attrs complete = True.  Each point's ``status`` is its run folder's (:func:`point_status`);
its ``state`` sums it up with the SLURM task's state when it was submitted (:func:`point_state`):
queued, running, done, failed, killed or missing.
"""
from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ..config import MillConfig, changed_fields, dump_toml, load_config
from ..errors import RunFolderBusy, UserError
from ..figures import render
from ..fileio import ATOMIC_PARTS, atomic_write_json, atomic_write_text, claim_output_dir, read_json
from ..runfolder import LOCK_FILE, claim_run_dir, read_lock, release_run_dir, run_status, safe_subdir, wall_time_s
from ..validation import shown
from .spec import SweepSpec

COMPLETE, MISSING, RUNNING, KILLED, INTERRUPTED = "complete", "missing", "running", "killed", "interrupted"
STATUS_FILE = "sweep.json"
LOCK_DIR = "lock"
POINT_LOG = "sweep-point.log"
#: what a sweep folder holds (module docstring): what `pygrind sweep` accepts in a folder it is given
SWEEP_ENTRIES = ("sweep.toml", STATUS_FILE, "conditions", "points", LOCK_DIR, "jobs", "scaleup", "sweep_points.png",
                 ATOMIC_PARTS)
STATES = ("queued", "running", "done", "failed", "killed", "missing")

#: SLURM job states (squeue/sacct) by what they mean for a point
SLURM_QUEUED = {"PENDING", "CONFIGURING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED", "RESV_DEL_HOLD"}
SLURM_RUNNING = {"RUNNING", "COMPLETING", "SIGNALING", "STAGE_OUT", "RESIZING", "SUSPENDED", "STOPPED"}
SLURM_KILLED = {"CANCELLED", "TIMEOUT", "PREEMPTED", "NODE_FAIL", "DEADLINE", "BOOT_FAIL", "REVOKED"}
SLURM_FAILED = {"FAILED", "OUT_OF_MEMORY", "SPECIAL_EXIT"}


# ----------------------------------------------------------------------------- the sweep folder's lock
class SweepLock:
    """The sweep folder's lock: SWEEP_DIR/lock claimed as a run folder (run.lock with pid, host and
    start time; a stale lock of a dead process is taken over), released on exit.  Re-entrant within
    a process.  Waits up to timeout_s for another holder, then RunFolderBusy naming it."""
    _held: dict[str, int] = {}

    def __init__(self, sweep_dir: str | Path, timeout_s: float = 120.0, poll_s: float = 0.1):
        self.dir = Path(sweep_dir) / LOCK_DIR
        self.timeout_s, self.poll_s = timeout_s, poll_s
        self.key = str(self.dir.resolve())

    def __enter__(self) -> "SweepLock":
        if self._held.get(self.key):
            self._held[self.key] += 1
            return self
        t0 = time.monotonic()
        while True:
            try:
                claim_run_dir(self.dir, overwrite=True)
                break
            except RunFolderBusy:
                if time.monotonic() - t0 > self.timeout_s:
                    lk = read_lock(self.dir) or {}
                    raise RunFolderBusy(
                        f"sweep folder {self.dir.parent} is busy: pygrind pid {lk.get('pid')} on "
                        f"{lk.get('host')} (since {lk.get('started_at')}) holds {self.dir / LOCK_FILE} "
                        f"for more than {self.timeout_s:g} s; if that process is gone (a node that "
                        f"failed), remove that file") from None
                time.sleep(self.poll_s)
        self._held[self.key] = 1
        return self

    def __exit__(self, *exc) -> None:
        self._held[self.key] -= 1
        if not self._held[self.key]:
            del self._held[self.key]
            release_run_dir(self.dir)


# ----------------------------------------------------------------------------- point state
def _read_json(p: Path) -> dict | None:
    """A JSON object file of the sweep (sweep.json, a summary), None if it is missing, unreadable
    or not an object (a damaged sweep.json is rewritten from the point folders)."""
    if not p.is_file():
        return None
    try:
        d = read_json(p, "sweep record")
    except (OSError, UserError):
        return None
    return d if isinstance(d, dict) else None


def _comparable(cond: dict) -> dict:
    return {k: v for k, v in cond.items() if k not in ("run",)}


def point_status(point_dir: str | Path, cfg: MillConfig | None = None) -> str:
    """The run folder's status (:func:`pygrind.runfolder.run_status`): 'missing' (no folder),
    'running' or 'killed' (its run.lock names a live or a dead `pygrind run`), 'complete', or why
    not: 'interrupted', 'failed', 'no-summary', 'energy-incomplete'.

    Raises UserError if a complete run exists for a different condition than cfg (the sweep file changed)."""
    d = Path(point_dir)
    if not d.exists():
        return MISSING
    st = run_status(d)
    if st != COMPLETE:
        return st
    s = _read_json(d / "summary.json") or {}
    if cfg is not None and _comparable(s.get("condition", {})) != _comparable(cfg.to_dict()):
        diff = [f"{name}: run {v} != sweep {b}"
                for name, b, v in changed_fields(cfg.to_dict(), _comparable(s.get("condition", {})))]
        raise UserError(f"{d} holds a complete run of a different condition ({'; '.join(diff[:4]) or 'name'}); "
                        f"the sweep file changed. Use another --out, or move that folder away yourself")
    return COMPLETE


def point_state(status: str, slurm_state: str | None = None, lock_host: str | None = None) -> str:
    """queued, running, done, failed, killed or missing: a point's run-folder status together with
    the state of its latest SLURM task (None: never submitted, or unknown to SLURM by now).

    A task that ended while its point's run.lock (of another host: its pid cannot be checked from
    here) still says running left a killed run."""
    s = (slurm_state or "").split()[0].rstrip("+") if slurm_state else ""
    if s in SLURM_QUEUED:
        return "queued"
    if s in SLURM_RUNNING:
        return "done" if status == COMPLETE else "running"
    if status == COMPLETE:
        return "done"
    if status == RUNNING:
        ended = s and s not in SLURM_QUEUED | SLURM_RUNNING
        return KILLED if ended and lock_host not in (None, socket.gethostname()) else "running"
    if s in SLURM_KILLED or status in (KILLED, INTERRUPTED):
        return KILLED
    if status == MISSING:
        return "failed" if s else MISSING
    return "failed"


def move_aside(point_dir: Path) -> Path:
    """Rename an incomplete point folder to NAME.failed-N (N = 1, 2, ...); never deletes."""
    n = 1
    while (point_dir.parent / f"{point_dir.name}.failed-{n}").exists():
        n += 1
    dest = point_dir.parent / f"{point_dir.name}.failed-{n}"
    os.rename(point_dir, dest)
    return dest


def attempts(point_dir: Path) -> list[str]:
    return sorted((p.name for p in point_dir.parent.glob(point_dir.name + ".failed-*")),
                  key=lambda s: int(s.rsplit("-", 1)[1]) if s.rsplit("-", 1)[1].isdigit() else 0)


def point_error(point_dir: Path) -> str | None:
    """Why a point's run did not complete: its summary's error, else the last line of its
    sweep-point.log that mentions an error (else its last line)."""
    s = _read_json(point_dir / "summary.json") or {}
    if s.get("error"):
        return str(s["error"])[:500]
    try:
        lines = (point_dir / POINT_LOG).read_text(errors="replace").strip().splitlines()
    except OSError:
        return None
    for ln in reversed(lines):
        if "error" in ln.lower():
            return ln.strip()[:500]
    return lines[-1][:500] if lines else None


# ----------------------------------------------------------------------------- sweep folder
def prepare_sweep_dir(spec: SweepSpec, sweep_dir: str | Path) -> Path:
    """Claim the folder (:func:`pygrind.fileio.claim_output_dir`: no link, nothing but a sweep's
    entries, SWEEP_ENTRIES, in it), write sweep.toml and conditions/NAME.toml (atomically)."""
    sd = claim_output_dir(sweep_dir, SWEEP_ENTRIES)
    for sub in ("conditions", "points"):
        safe_subdir(sd, sub)
    if spec.source:
        atomic_write_text(sd / "sweep.toml", spec.source)
    for p in spec.points:
        cp = sd / "conditions" / f"{p.name}.toml"
        text = dump_toml(p.cfg)
        if not cp.exists() or cp.read_text() != text:
            atomic_write_text(cp, text)
    return sd


def _row(sd: Path, name: str, overrides: dict, lifter_mm: float, reference: str, cfg: MillConfig | None,
         prev: dict, slurm: dict | None) -> dict:
    """One point's entry of sweep.json from its run folder (and its SLURM task, if any)."""
    pdir = sd / "points" / name
    mismatch = None
    try:
        st = point_status(pdir, cfg)
    except UserError as e:
        st, mismatch = "mismatch", str(e)
    s = _read_json(pdir / "summary.json") or {}
    row = {"name": name, "dir": f"points/{name}", "condition": f"conditions/{name}.toml",
           "overrides": overrides, "lifter_mm": lifter_mm, "reference": reference, "status": st,
           "attempts": [f"points/{a}" for a in attempts(pdir)],
           "wall_time_s": wall_time_s(s) if st == COMPLETE else None}
    if st not in (COMPLETE, MISSING, RUNNING):
        row["error"] = mismatch or prev.get("error") or point_error(pdir)
    lock_host = (read_lock(pdir) or {}).get("host") if st == RUNNING else None
    # a SLURM state is only as fresh as the squeue/sacct call that gave it: kept task, not its state
    sl = slurm or ({k: v for k, v in prev["slurm"].items() if k != "state"} if prev.get("slurm") else None)
    if sl:
        row["slurm"] = sl
    row["state"] = point_state(st, (sl or {}).get("state"), lock_host)
    return row


def write_status(spec: SweepSpec, sweep_dir: str | Path, extra: dict[str, dict] | None = None,
                 slurm: dict[str, dict] | None = None) -> dict:
    """Scan every point folder and write sweep.json atomically, under the sweep folder's lock.

    extra: point -> fields to set (the scheduler's 'error' of a point that just failed);
    slurm: point -> its latest SLURM task ({'job', 'task', 'state', 'log'}), kept from the previous
    sweep.json where not given.  Points of another spec of the same folder are kept."""
    sd = Path(sweep_dir)
    with SweepLock(sd):
        old = _read_json(sd / STATUS_FILE) or {}
        old_pts = {p["name"]: p for p in old.get("points", []) if isinstance(p, dict) and "name" in p}
        pts = []
        for p in spec.points:
            prev = old_pts.get(p.name, {})
            row = _row(sd, p.name, p.overrides, p.lifter_mm, p.reference, p.cfg,
                       {**prev, **(extra or {}).get(p.name, {})}, (slurm or {}).get(p.name))
            if row["status"] in (COMPLETE, MISSING, RUNNING):
                row.pop("error", None)
            pts.append(row)
        names = {p.name for p in spec.points}
        for name, prev in old_pts.items():     # points of another spec of the same folder (kept)
            if name not in names:
                pts.append(_refresh_row(sd, prev, (slurm or {}).get(name)))
        doc = {**spec.to_dict(), "updated_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "counts": _counts(pts),
               "points": pts}
        atomic_write_json(sd / STATUS_FILE, doc)
    return doc


def _counts(pts: list[dict]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in pts:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return counts


def _refresh_row(sd: Path, prev: dict, slurm: dict | None = None) -> dict:
    """A sweep.json entry recomputed from its run folder (the condition from conditions/NAME.toml)."""
    name = prev["name"]
    try:
        cfg = load_config(sd / prev.get("condition", f"conditions/{name}.toml"))
    except (UserError, OSError, ValueError):
        cfg = None
    row = _row(sd, name, prev.get("overrides", {}), prev.get("lifter_mm"), prev.get("reference", name), cfg,
               prev, slurm)
    if row["status"] in (COMPLETE, MISSING, RUNNING):
        row.pop("error", None)
    return row


def read_status(sweep_dir: str | Path) -> dict:
    """sweep.json of a sweep folder as written (UserError if it is not a sweep folder or the file is
    damaged)."""
    sd = Path(sweep_dir)
    f = sd / STATUS_FILE
    if not f.is_file():
        raise UserError(f"{f} does not exist: {sd} is not a sweep folder (run `pygrind sweep SWEEP.toml` first)")
    rewrite = f"`pygrind sweep SWEEP.toml --out {sd}` rewrites it from the point folders"
    try:
        doc = read_json(f, "the sweep's status file")
    except UserError as e:
        raise UserError(f"{e}; {rewrite}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("points"), list):
        raise UserError(f"{f}: not a sweep status file (no list of points); {rewrite}")
    for i, p in enumerate(doc["points"]):
        why = _point_entry_problem(p)
        if why:
            raise UserError(f"{f}: points[{i}] {why}; {rewrite}")
    return doc


#: the entries of a point in sweep.json and their JSON types
POINT_ENTRY = {"name": str, "dir": str, "condition": str, "status": str, "reference": str, "overrides": dict,
               "lifter_mm": (int, float)}


def _point_entry_problem(p) -> str | None:
    """Why a point entry of sweep.json is not one (an entry missing or of the wrong type, a folder
    or condition outside the sweep folder), None if it is."""
    if not isinstance(p, dict):
        return "is not a JSON object"
    for k, t in POINT_ENTRY.items():
        if k in p and (not isinstance(p[k], t) or isinstance(p[k], bool)):
            return f"{k} = {shown(p[k])} is of the wrong type"
    for k in ("name", "dir", "condition", "status"):
        if k not in p:
            return f"has no {k}"
    for k in ("dir", "condition"):
        rel = Path(p[k])
        if rel.is_absolute() or ".." in rel.parts or not p[k]:
            return f"{k} = {shown(p[k])} is not a path inside the sweep folder"
    return None


def refresh_status(sweep_dir: str | Path, slurm: dict[str, dict] | None = None, write: bool = False) -> dict:
    """sweep.json with every point's status recomputed from its run folder now (and its SLURM task
    from `slurm`); written back (under the sweep folder's lock) only if write."""
    sd = Path(sweep_dir)
    doc = read_status(sd)

    def build() -> dict:
        pts = [_refresh_row(sd, p, (slurm or {}).get(p.get("name")))
               for p in doc["points"] if isinstance(p, dict) and "name" in p]
        return {**doc, "updated_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "counts": _counts(pts), "points": pts}

    if not write:
        return build()
    with SweepLock(sd, timeout_s=10.0):
        new = build()
        atomic_write_json(sd / STATUS_FILE, new)
    return new


# ----------------------------------------------------------------------------- result object
@dataclass
class SweepResult:
    """The points of a sweep folder and their state (what `pygrind sweep` runs, submits or reports).

    ``table``: one row per point; ``save(folder)``: sweep.json; ``plot(target)``: the points' wall
    times by state (sweep_points.png); ``to_dict()``; ``report()``: the text the command prints."""
    sweep_dir: Path
    doc: dict                                          # sweep.json
    ran: list[str] = field(default_factory=list)       # points started by this call
    skipped: list[str] = field(default_factory=list)   # already complete, or running elsewhere
    moved: dict[str, str] = field(default_factory=dict)   # point -> the folder it was moved to
    cost: list[str] = field(default_factory=list)      # projected wall times, and where they come from
    submitted: dict[str, Any] | None = None            # --submit: job id, points sent, script
    selected: list[str] | None = None                  # the points asked for (--only); None: all

    @property
    def name(self) -> str:
        return str(self.doc.get("name", self.sweep_dir.name))

    @property
    def points(self) -> list[dict]:
        return list(self.doc.get("points", []))

    @property
    def status(self) -> dict[str, str]:
        """point -> its run folder's status (complete, missing, interrupted, failed, ...)."""
        return {p["name"]: p["status"] for p in self.points}

    @property
    def states(self) -> dict[str, str]:
        """point -> queued, running, done, failed, killed or missing."""
        return {p["name"]: p.get("state") or point_state(p["status"]) for p in self.points}

    @property
    def counts(self) -> dict[str, int]:
        return dict(self.doc.get("counts", {}))

    @property
    def ok(self) -> bool:
        """Whether every point asked for (all, or those of --only) is complete."""
        st = self.status
        return all(st.get(n) == COMPLETE for n in (self.selected if self.selected is not None else st))

    def run_dir(self, point: str) -> Path:
        for p in self.points:
            if p["name"] == point:
                return self.sweep_dir / p["dir"]
        raise UserError(f"no point {point!r} in {self.sweep_dir}; points: {', '.join(self.status)}")

    @property
    def table(self):
        """One row per point: state, status, run folder, lifter height (mm), reference, the varied
        values (their keys as columns), wall time (s), error, attempts, SLURM task and its log."""
        rows = []
        for p in self.points:
            sl = p.get("slurm") or {}
            rows.append({"point": p["name"], "state": p.get("state") or point_state(p["status"]),
                         "status": p["status"], "run_dir": str(self.sweep_dir / p["dir"]),
                         "lifter_mm": p.get("lifter_mm"), "reference": p.get("reference"),
                         **(p.get("overrides") or {}), "wall_time_s": p.get("wall_time_s"),
                         "error": p.get("error"), "attempts": len(p.get("attempts") or []),
                         "slurm_task": f"{sl['job']}_{sl['task']}" if sl.get("job") else None,
                         "slurm_state": sl.get("state"), "task_log": sl.get("log")})
        return pd.DataFrame(rows)

    def to_dict(self) -> dict:
        return {**self.doc, "sweep_dir": str(self.sweep_dir), "ran": self.ran, "skipped": self.skipped,
                "moved": self.moved, "cost": self.cost, "submitted": self.submitted, "selected": self.selected}

    def save(self, folder: str | Path | None = None) -> Path:
        """Write sweep.json (the status file the command keeps) into folder (default the sweep folder)."""
        folder = Path(folder) if folder is not None else self.sweep_dir
        folder.mkdir(parents=True, exist_ok=True)
        return atomic_write_json(folder / STATUS_FILE, self.doc)

    def plot(self, target=None):
        """Wall time of every point (min), coloured by state: into a folder (sweep_points.png), an
        Axes, or a new Figure (target None); see pygrind.figures.render."""
        return render(target, [("sweep_points.png", (max(5.0, 0.45 * len(self.points) + 2), 4), 1,
                                lambda ax: _draw_points(ax, self))])

    def report(self) -> str:
        """Per point: its state, folder and, where it did not finish, why (and the task's log)."""
        lines = [f"sweep {self.name}: {len(self.points)} point(s) in {self.sweep_dir}"]
        width = max([len(p["name"]) for p in self.points] + [5])
        for p in self.points:
            st = p.get("state") or point_state(p["status"])
            sl = p.get("slurm") or {}
            bits = [f"  {p['name']:{width}s}  {st:8s} {p['dir']}"]
            if st == "done" and p.get("wall_time_s"):
                bits.append(f"({p['wall_time_s']:.0f} s)")
            if p["status"] not in (COMPLETE, MISSING) and p["status"] != st:
                bits.append(f"[folder: {p['status']}]")
            if sl.get("job"):
                bits.append(f"task {sl['job']}_{sl['task']}" + (f" {sl['state']}" if sl.get("state") else ""))
            if st in ("failed", "killed"):
                if p.get("error"):
                    bits.append(f"- {p['error']}")
                if sl.get("log"):
                    bits.append(f"- log {sl['log']}")
            lines.append(" ".join(bits))
        counts: dict[str, int] = {}
        for st in self.states.values():
            counts[st] = counts.get(st, 0) + 1
        lines.append("states: " + ", ".join(f"{k} {counts[k]}" for k in STATES if k in counts))
        return "\n".join(lines)


def _draw_points(ax, res: SweepResult) -> None:
    colours = {"done": "C2", "running": "C0", "queued": "0.6", "failed": "C3", "killed": "C1", "missing": "0.85"}
    pts = res.points
    names = [p["name"] for p in pts]
    walls = [(p.get("wall_time_s") or 0.0) / 60 for p in pts]
    states = [p.get("state") or point_state(p["status"]) for p in pts]
    ax.bar(range(len(pts)), walls, color=[colours.get(s, "0.5") for s in states])
    ax.set_xticks(range(len(pts)))
    ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("wall time of the point's run (min)")
    seen = []
    for s in states:
        if s not in seen:
            seen.append(s)
            ax.bar([0], [0], color=colours.get(s, "0.5"), label=s)
    ax.legend(fontsize=7)
    ax.set_title(f"sweep {res.name}: {len(pts)} points", fontsize=9)
