"""Sweeps of operating conditions: one normal `pygrind run` folder per point (Lee 2022, §3.4.5-3.4.6).

Sweep file (TOML)::

    name = "J"                          # letters, digits, '-', '_', '.'
    base = "base.toml"                  # a condition TOML (relative to the sweep file) or inline tables:
    # [base.sim]  settle_time_s = 0.6 ...
    lifters = [8, 12, 16]               # optional: mill.lifter_height_mm of every point (mm)
    grid = "product"                    # "product" (default) or "zip" over the [vary] lists
    cores = 2                           # core budget of `pygrind sweep`
    procs_per_point = 1                 # MPI ranks of each point (its LIGGGHTS profile's n_ranks)
    [vary]
    "balls.filling_J" = [0.2, 0.3, 0.4]
    [reference]                         # relative S against this point, per lifter height
    "balls.filling_J" = 0.2             # (default: the first value of every [vary] list)
    [quick]                             # overrides applied with --quick (default: the three times below)
    "sim.settle_time_s" = 0.5
    "sim.stabilization_time_s" = 1.5
    "sim.record_time_s" = 2.0
    [analysis]                          # defaults of `pygrind scaleup`
    xE0 = [0.0, 2.0, 6.0]               # J*mm/kg
    Eb = [8.1, 16.2]                    # J/kg
    c = "dry"                           # Eq. (3.26) coefficient: "dry", "wet" or a number
    [cluster]                           # used by --emit-jobs
    launcher = "srun -n {n}"            # the points' LIGGGHTS launcher inside a job (--emit-jobs)
    sbatch = ["--time=02:00:00"]        # extra #SBATCH options
    max_parallel = 0                    # job-array throttle (0: none)

Instead of [vary], ``points = [{"balls.filling_J" = 0.2}, ...]`` lists the overrides of each point.

Sweep folder::

    sweep.toml  sweep.json              the sweep file as given; status of every point (atomic writes)
    conditions/NAME.toml                resolved condition of every point
    points/NAME/                        the run folder (`pygrind run ... --out points/NAME`)
    points/NAME.failed-N/               earlier incomplete attempts, moved aside (never deleted)
    jobs/                               --emit-jobs: commands.txt, sweep_array.sbatch

A point is complete iff its summary.json says "complete" and (energy.mode != "off") its energy.h5
has attrs complete = True.  Restarting a sweep skips complete points and moves the others aside.

Each point runs with the sweep's LIGGGHTS profile (pygrind.engine.profile: the user's profile file,
environment, --profile, --launcher) on procs_per_point ranks without progress bars, written to
points/NAME/profile.toml and passed to the point's `pygrind run --profile`. The condition files never
carry machine settings.
"""
from __future__ import annotations

import fcntl
import itertools
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import ConfigError, MillConfig, NAME_RE, SECTION_CLASSES, dump_toml, from_dict
from ..derived import derive
from ..engine.profile import LiggghtsProfile, check_field, resolve_profile
from ..runfolder import run_status
from ..errors import UserError
from ..runfolder import pid_alive, wall_time_s
from ..fileio import atomic_write_json, atomic_write_text, safe_open_for_write
from ..signals import child_setup, install_sigterm_as_interrupt
from ..validation import check, choice, integer

LIFTER_KEY = "mill.lifter_height_mm"
ALIASES = {"balls.filling_J": "J", "rock.filling_U": "U", "mill.diameter_mm": "Dmm", "balls.diameter_mm": "dmm",
           "mill.speed_fraction": "phi", LIFTER_KEY: "lift", "mill.lifter_half_angle_deg": "ang"}
DEFAULT_QUICK = {"sim.settle_time_s": 0.5, "sim.stabilization_time_s": 1.5, "sim.record_time_s": 2.0}
DEFAULT_ANALYSIS = {"xE0": [0.0, 2.0, 6.0], "Eb": [8.1, 16.2], "c": "dry", "reference_lifter_mm": 12.0}
TOP_KEYS = {"name", "base", "lifters", "grid", "cores", "procs_per_point", "vary", "points", "reference",
            "quick", "analysis", "cluster"}
CLUSTER_KEYS = {"launcher", "sbatch", "max_parallel", "python"}
COMPLETE, MISSING, RUNNING = "complete", "missing", "running"


# ----------------------------------------------------------------------------- spec
@dataclass
class Point:
    name: str
    overrides: dict[str, Any]          # "section.key" -> value (lifter included)
    cfg: MillConfig
    reference: str = ""                # name of the point S is normalised to

    @property
    def lifter_mm(self) -> float:
        return float(self.cfg.mill.lifter_height_mm)


@dataclass
class SweepSpec:
    name: str
    points: list[Point]
    vary_keys: list[str]               # varied keys except the lifter, in order
    reference: dict[str, Any]
    lifters: list[float]
    cores: int = 2
    procs_per_point: int = 1
    quick: bool = False
    analysis: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_ANALYSIS))
    cluster: dict[str, Any] = field(default_factory=dict)
    source: str = ""                   # text of the sweep file
    source_path: str = ""
    base_overrides: dict[str, Any] = field(default_factory=dict)   # --set given with the sweep

    def point(self, name: str) -> Point:
        for p in self.points:
            if p.name == name:
                return p
        raise UserError(f"no point {name!r} in sweep {self.name}; points: {', '.join(p.name for p in self.points)}")

    def to_dict(self) -> dict:
        return {"name": self.name, "vary_keys": self.vary_keys, "reference": self.reference,
                "lifters": self.lifters, "cores": self.cores, "procs_per_point": self.procs_per_point,
                "quick": self.quick, "analysis": self.analysis, "cluster": self.cluster,
                "sweep_file": self.source_path, "base_overrides": self.base_overrides}


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def point_name(overrides: dict[str, Any]) -> str:
    """'J0.3_lift12' from {'balls.filling_J': 0.3, 'mill.lifter_height_mm': 12}."""
    parts = [f"{ALIASES.get(k, k.split('.')[-1])}{_fmt(v)}" for k, v in overrides.items()]
    return "_".join(parts) or "base"


def _split_key(where: str, key: str) -> tuple[str, str]:
    parts = key.split(".")
    if len(parts) != 2:
        raise ConfigError(f"{where}: key {key!r} must be 'section.field', e.g. 'balls.filling_J'")
    sec, k = parts
    if sec == "run":
        raise ConfigError(f"{where}: {key!r}: machine settings are not part of a condition and cannot vary "
                          f"between points; use cores, procs_per_point, [cluster] and the LIGGGHTS profile")
    if sec not in SECTION_CLASSES:
        raise ConfigError(f"{where}: unknown section {sec!r} in {key!r}; allowed: {', '.join(SECTION_CLASSES)}")
    known = SECTION_CLASSES[sec].__dataclass_fields__
    if k not in known:
        raise ConfigError(f"{where}: unknown key {key!r}; allowed in [{sec}]: {', '.join(known)}")
    return sec, k


def _apply(d: dict, overrides: dict[str, Any], where: str) -> dict:
    d = json.loads(json.dumps(d))
    for key, v in overrides.items():
        sec, k = _split_key(where, key)
        d.setdefault(sec, {})[k] = v
    return d


def _base_dict(raw, sweep_path: Path | None) -> dict:
    if raw is None:
        return {}
    if isinstance(raw, str):
        p = Path(raw)
        if not p.is_absolute() and sweep_path is not None:
            p = sweep_path.parent / p
        from ..config import read_config_text
        text = read_config_text(p, f"base = {raw!r}: condition file")
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"base = {raw!r}: {p} is not valid TOML: {e}") from None
    if isinstance(raw, dict):
        return raw
    raise ConfigError(f"base = {raw!r}: expected a path to a condition TOML or inline [base.*] tables")


def _number_list(where: str, v) -> list:
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{where} = {v!r}: expected a non-empty list")
    return v


def parse_sweep(data: dict, sweep_path: str | Path | None = None, quick: bool = False,
                base_overrides: dict[str, Any] | None = None, source: str = "") -> SweepSpec:
    """Validate a sweep table and build every point's MillConfig up front (ConfigError naming the field)."""
    sp = Path(sweep_path) if sweep_path else None
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise ConfigError(f"sweep: unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(TOP_KEYS))}")
    name = data.get("name", sp.stem if sp else "sweep")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ConfigError(f"sweep name = {name!r}: allowed are 1-64 letters, digits, '-', '_', '.'")
    cores = check("cores", data.get("cores", 2), integer(1, 100000), ConfigError)
    ppp = check("procs_per_point", data.get("procs_per_point", 1), integer(1, 4096), ConfigError)
    if ppp > cores:
        raise ConfigError(f"procs_per_point = {ppp} exceeds cores = {cores}; allowed [1, {cores}]")
    base = _sweep_base(data, sp, quick, base_overrides)
    rows, keys = _point_rows(data)
    vary_keys = [k for k in keys if k != LIFTER_KEY]
    ref = _reference(data, rows, vary_keys)
    points = _build_points(rows, base, name)
    _assign_references(points, ref)
    return SweepSpec(name, points, vary_keys, dict(ref), sorted({p.lifter_mm for p in points}), cores, ppp,
                     quick, _analysis(data), _cluster(data), source, str(sp.resolve()) if sp else "",
                     dict(base_overrides or {}))


def _sweep_base(data: dict, sp: Path | None, quick: bool, base_overrides: dict[str, Any] | None) -> dict:
    """The base condition as a dict: the base file, then --set overrides, then [quick] if quick."""
    base = _base_dict(data.get("base"), sp)
    if "name" in base:
        base = {k: v for k, v in base.items() if k != "name"}
    quick_ov = dict(DEFAULT_QUICK)
    if "quick" in data:
        if not isinstance(data["quick"], dict):
            raise ConfigError("[quick] must be a table of 'section.key' = value")
        quick_ov = dict(data["quick"])
    base = _apply(base, base_overrides or {}, "--set")
    return _apply(base, quick_ov, "[quick]") if quick else base


def _lifters(data: dict) -> list[float] | None:
    lifters = data.get("lifters")
    if lifters is None:
        return None
    lifters = _number_list("lifters", lifters)
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in lifters):
        raise ConfigError(f"lifters = {lifters!r}: expected lifter heights in mm (numbers)")
    return [float(x) for x in lifters]


def _point_rows(data: dict) -> tuple[list[dict], list[str]]:
    """Every point's overrides ([vary] as a product or zip grid, or points = [...]; times lifters) and
    the keys that vary."""
    if "vary" in data and "points" in data:
        raise ConfigError("sweep: give either [vary] or points = [...], not both")
    grid = check("grid", data.get("grid", "product"), choice("product", "zip"), ConfigError)
    lifters = _lifters(data)
    if "vary" in data:
        vary = data["vary"]
        if not isinstance(vary, dict) or not vary:
            raise ConfigError("[vary] must be a non-empty table of 'section.key' = [values]")
        keys = list(vary)
        lists = [_number_list(f"vary.{k!r}", vary[k]) for k in keys]
        for k in keys:
            _split_key("[vary]", k)
            if k == LIFTER_KEY and lifters is not None:
                raise ConfigError(f"[vary] {LIFTER_KEY!r} and lifters = [...] both set the lifter height")
        if grid == "zip":
            if len({len(x) for x in lists}) != 1:
                raise ConfigError(f"grid = 'zip' needs [vary] lists of equal length; got "
                                  f"{', '.join(f'{k}: {len(x)}' for k, x in zip(keys, lists))}")
            combos = list(zip(*lists))
        else:
            combos = list(itertools.product(*lists))
        rows = [dict(zip(keys, c)) for c in combos]
    elif "points" in data:
        rows = data["points"]
        if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
            raise ConfigError("points must be a non-empty list of tables of 'section.key' = value")
        keys = list(dict.fromkeys(k for r in rows for k in r))
        for k in keys:
            _split_key("points", k)
    else:
        rows, keys = [{}], []
    if lifters is not None:
        rows = [{**r, LIFTER_KEY: h} for h in lifters for r in rows]
    return rows, keys


def _reference(data: dict, rows: list[dict], vary_keys: list[str]) -> dict:
    """[reference] (default: the first point's varied values), checked against the varied keys."""
    ref = data.get("reference")
    if ref is None:
        ref = {k: rows[0][k] for k in vary_keys if k in rows[0]}
    if not isinstance(ref, dict):
        raise ConfigError("[reference] must be a table of 'section.key' = value")
    for k in ref:
        if k not in vary_keys:
            raise ConfigError(f"[reference] key {k!r} is not varied; allowed: {', '.join(vary_keys) or '(none)'}")
    return ref


def _build_points(rows: list[dict], base: dict, name: str) -> list[Point]:
    """One validated MillConfig per row (named SWEEP-POINT), duplicates refused."""
    points: list[Point] = []
    seen: set[str] = set()
    for r in rows:
        pname = point_name(r)
        if pname in seen:
            raise ConfigError(f"two points have the same overrides {r}")
        seen.add(pname)
        d = _apply(base, r, f"point {pname}")
        d["name"] = (f"{name}-{pname}")[:64]
        try:
            cfg = from_dict(d)
        except ConfigError as e:
            raise ConfigError(f"point {pname}: {e}") from None
        points.append(Point(pname, dict(r), cfg))
    return points


def _assign_references(points: list[Point], ref: dict) -> None:
    """Each point's reference: the point with its overrides and the [reference] values."""
    by_over = {json.dumps(p.overrides, sort_keys=True): p.name for p in points}
    for p in points:
        want = {**p.overrides, **ref}
        rn = by_over.get(json.dumps(want, sort_keys=True))
        if rn is None:
            raise ConfigError(f"[reference] {ref}: point {p.name} has no reference point with overrides {want}")
        p.reference = rn


def _analysis(data: dict) -> dict:
    """[analysis] over its defaults (the material grid as float lists)."""
    analysis = dict(DEFAULT_ANALYSIS)
    an = data.get("analysis", {})
    if not isinstance(an, dict):
        raise ConfigError("[analysis] must be a table")
    for k, v in an.items():
        if k not in DEFAULT_ANALYSIS:
            raise ConfigError(f"[analysis] unknown key {k!r}; allowed: {', '.join(DEFAULT_ANALYSIS)}")
        analysis[k] = v
    for k in ("xE0", "Eb"):
        vals = _number_list(f"analysis.{k}", analysis[k])
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals):
            raise ConfigError(f"analysis.{k} = {vals!r}: expected numbers")
        analysis[k] = [float(x) for x in vals]
    return analysis


def _cluster(data: dict) -> dict:
    """[cluster] checked (launcher validated like the profile's, one-line sbatch options)."""
    cluster = data.get("cluster", {})
    if not isinstance(cluster, dict) or set(cluster) - CLUSTER_KEYS:
        raise ConfigError(f"[cluster] unknown key(s) {', '.join(sorted(set(cluster) - CLUSTER_KEYS))}; "
                          f"allowed: {', '.join(sorted(CLUSTER_KEYS))}")
    if "launcher" in cluster:
        check_field("[cluster]", "launcher", cluster["launcher"])
    if "max_parallel" in cluster:
        check("cluster.max_parallel", cluster["max_parallel"], integer(0, 100000), ConfigError)
    if "sbatch" in cluster and (not isinstance(cluster["sbatch"], list)
                                or not all(isinstance(x, str) and "\n" not in x for x in cluster["sbatch"])):
        raise ConfigError(f"cluster.sbatch = {cluster['sbatch']!r}: expected a list of one-line strings")
    return dict(cluster)


def load_sweep(path: str | Path, quick: bool = False, base_overrides: dict[str, Any] | None = None) -> SweepSpec:
    from ..config import read_config_text
    p = Path(path)
    text = read_config_text(p, "sweep file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: invalid TOML: {e}") from None
    return parse_sweep(data, p, quick, base_overrides, text)


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """--set section.key=value (value parsed as TOML if it can be, else as a string)."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ConfigError(f"--set {it!r}: expected section.key=value")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"x = {v.strip()}")["x"]
        except tomllib.TOMLDecodeError:
            out[k.strip()] = v.strip()
    return out


def default_sweep_dir(spec: SweepSpec, root: str | Path = "sweeps") -> Path:
    return Path(root) / (spec.name + ("-quick" if spec.quick else ""))


# ----------------------------------------------------------------------------- point state
def _read_json(p: Path) -> dict | None:
    """A JSON object file of the sweep (sweep.json, a lock, a summary), None if it is missing,
    unreadable or not an object (a damaged file is rewritten from the point folders)."""
    try:
        d = json.loads(p.read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError, OSError):
        return None
    return d if isinstance(d, dict) else None


LOCK = ".sweep-lock.json"


def lock_holder(point_dir: Path) -> dict | None:
    """The lock of a point being run (pid, host) if its process is alive (or on another host)."""
    lk = _read_json(point_dir / LOCK)
    if not lk:
        return None
    if lk.get("host") != socket.gethostname():
        return lk if not (point_dir / "summary.json").exists() else None
    pid = int(lk.get("pid", -1))
    if pid > 0 and pid_alive(pid):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            cmd = ""
        if not cmd or str(point_dir.resolve()) in cmd or point_dir.name in cmd:
            return lk
    return None


def _comparable(cond: dict) -> dict:
    return {k: v for k, v in cond.items() if k not in ("run",)}


def point_status(point_dir: str | Path, cfg: MillConfig | None = None) -> str:
    """'missing', 'running', 'complete', or why not: 'interrupted', 'failed', 'no-summary', 'energy-incomplete'.

    Raises UserError if a complete run exists for a different condition than cfg (the sweep file changed)."""
    d = Path(point_dir)
    if not d.exists():
        return MISSING
    if lock_holder(d):
        return RUNNING
    st = run_status(d)
    if st != COMPLETE:
        return st
    s = _read_json(d / "summary.json")
    if cfg is not None and _comparable(s.get("condition", {})) != _comparable(cfg.to_dict()):
        diff = [f"{sec}.{k}: run {v} != sweep {cfg.to_dict().get(sec, {}).get(k)}"
                for sec, tab in _comparable(s.get("condition", {})).items() if isinstance(tab, dict)
                for k, v in tab.items() if cfg.to_dict().get(sec, {}).get(k) != v]
        raise UserError(f"{d} holds a complete run of a different condition ({'; '.join(diff[:4]) or 'name'}); "
                        f"the sweep file changed. Use another --out, or move that folder away yourself")
    return COMPLETE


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


# ----------------------------------------------------------------------------- sweep folder
def prepare_sweep_dir(spec: SweepSpec, sweep_dir: str | Path) -> Path:
    """Create the folder, write sweep.toml and conditions/NAME.toml (atomically)."""
    sd = Path(sweep_dir)
    (sd / "conditions").mkdir(parents=True, exist_ok=True)
    (sd / "points").mkdir(exist_ok=True)
    if spec.source:
        atomic_write_text(sd / "sweep.toml", spec.source)
    for p in spec.points:
        cp = sd / "conditions" / f"{p.name}.toml"
        text = dump_toml(p.cfg)
        if not cp.exists() or cp.read_text() != text:
            atomic_write_text(cp, text)
    return sd


def write_status(spec: SweepSpec, sweep_dir: str | Path, extra: dict[str, dict] | None = None) -> dict:
    """Scan every point folder and write sweep.json atomically (under a lock: jobs may run in parallel)."""
    sd = Path(sweep_dir)
    with safe_open_for_write(sd / ".sweep.lock", append=True) as lk:
        fcntl.flock(lk, fcntl.LOCK_EX)
        old = _read_json(sd / "sweep.json") or {}
        old_pts = {p["name"]: p for p in old.get("points", [])}
        pts = []
        for p in spec.points:
            pd_ = sd / "points" / p.name
            mismatch = None
            try:
                st = point_status(pd_, p.cfg)
            except UserError as e:
                st, mismatch = "mismatch", str(e)
            s = _read_json(pd_ / "summary.json") or {}
            row = {"name": p.name, "dir": f"points/{p.name}", "condition": f"conditions/{p.name}.toml",
                   "overrides": p.overrides, "lifter_mm": p.lifter_mm, "reference": p.reference,
                   "status": st, "attempts": [f"points/{a}" for a in attempts(pd_)],
                   "wall_time_s": wall_time_s(s) if st == COMPLETE else None}
            prev = old_pts.get(p.name, {})
            for k in ("error",):
                if k in prev and st != COMPLETE:
                    row[k] = prev[k]
            row.update((extra or {}).get(p.name, {}))
            if mismatch:
                row["error"] = mismatch
            if st == COMPLETE:
                row.pop("error", None)
            pts.append(row)
        names = {p.name for p in spec.points}
        for name, prev in old_pts.items():     # points of another spec of the same folder (kept)
            if name not in names:
                try:
                    prev = {**prev, "status": point_status(sd / prev.get("dir", f"points/{name}"))}
                except UserError:
                    pass
                pts.append(prev)
        counts: dict[str, int] = {}
        for r in pts:
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        doc = {**spec.to_dict(), "updated_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "counts": counts,
               "points": pts}
        atomic_write_json(sd / "sweep.json", doc)
    return doc


# ----------------------------------------------------------------------------- running
def _descendants(pid: int) -> list[int]:
    """All processes below pid (Linux /proc), e.g. the LIGGGHTS and extractor sessions of a runner."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat[stat.rindex(")") + 2:].split()[1])
        children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _start_time(pid: int) -> str | None:
    """Kernel start time of pid (field 22 of /proc/PID/stat): tells a process from a reused pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat[stat.rindex(")") + 2:].split()[19]


def _kill_if_same(pid: int, start: str | None) -> None:
    if start is not None and _start_time(pid) == start:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


PROFILE_FILE = "profile.toml"
#: variables a point's process must not see: its profile file is the whole of its machine settings
_PROFILE_ENV = ("PYGRIND_PROFILE", "PYGRIND_LIGGGHTS", "PYGRIND_LAUNCHER", "PYGRIND_NP")


def point_profile(spec: SweepSpec, profile: LiggghtsProfile | None = None,
                  launcher: str | None = None) -> LiggghtsProfile:
    """The LIGGGHTS profile of every point: `profile` (None: resolve_profile()) with the launcher
    replaced if given, on spec.procs_per_point ranks, no progress bars."""
    if launcher is not None:
        check_field("--launcher", "launcher", launcher)
    return (profile or resolve_profile()).with_(launcher=launcher, n_ranks=spec.procs_per_point, progress=False)


def point_command(cond_toml: Path, point_dir: Path, python: str = sys.executable,
                  profile: LiggghtsProfile | None = None) -> list[str]:
    """argv of one point: `pygrind run COND --out DIR --no-progress`, with the point's profile file
    (point_dir/profile.toml, written by the caller) and its rank count if a profile is given."""
    cmd = [python, "-m", "pygrind", "run", str(cond_toml), "--out", str(point_dir), "--no-progress"]
    if profile is not None:
        cmd += ["--profile", str(Path(point_dir) / PROFILE_FILE), "--np", str(profile.n_ranks)]
    return cmd


def sim_seconds(cfg: MillConfig) -> float:
    s = cfg.sim
    return s.settle_time_s + s.stabilization_time_s + s.record_time_s


class _LogTail:
    """Incremental reader of a running point's LIGGGHTS logs: simulated time reached (s)."""

    def __init__(self, point_dir: Path, dt: float):
        self.dir, self.dt, self.pos, self.step, self.rest = point_dir, dt, {}, 0, {}

    def sim_time(self) -> float:
        for name in ("log.settle", "log.rotate"):
            p = self.dir / name
            try:
                with open(p, "rb") as f:
                    f.seek(self.pos.get(name, 0))
                    chunk = f.read()
                    self.pos[name] = f.tell()
            except OSError:
                continue
            text = self.rest.get(name, "") + chunk.decode(errors="replace")
            lines = text.split("\n")
            self.rest[name] = lines.pop()
            for ln in lines:
                tok = ln.split()
                if len(tok) >= 5 and tok[0].isdigit():
                    try:
                        [float(t) for t in tok[1:5]]
                    except ValueError:
                        continue
                    self.step = max(self.step, int(tok[0]))
        return self.step * self.dt


@dataclass
class _Job:
    point: Point
    proc: subprocess.Popen
    tail: _LogTail
    total_s: float
    started: float
    log: Any
    credited: float = 0.0


@dataclass
class SweepResult:
    sweep_dir: Path
    status: dict[str, str]             # point -> final status
    ran: list[str]                     # points started by this call
    skipped: list[str]                 # already complete (or running elsewhere)
    moved: dict[str, str]              # point -> folder it was moved to
    doc: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return all(v == COMPLETE for v in self.status.values())


def _start(p: Point, sd: Path, python: str, profile: LiggghtsProfile) -> tuple[subprocess.Popen, Any]:
    pdir = sd / "points" / p.name
    pdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(pdir / PROFILE_FILE, profile.to_toml())
    log = safe_open_for_write(pdir / "sweep-point.log")
    cmd = point_command((sd / "conditions" / f"{p.name}.toml").resolve(), pdir.resolve(), python, profile)
    env = {k: v for k, v in os.environ.items() if k not in _PROFILE_ENV}
    proc = subprocess.Popen(cmd, cwd=sd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True, preexec_fn=child_setup(signal.SIGINT), env=env)
    atomic_write_json(pdir / LOCK, {"pid": proc.pid, "host": socket.gethostname(),
                                    "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": cmd},
                      indent=None)
    return proc, log


def _stop(jobs: list[_Job], grace_s: float = 120.0) -> None:
    """SIGINT each point (its runner stops LIGGGHTS and writes status 'interrupted'); whatever of a
    point (runner, LIGGGHTS, extractor) is still alive after grace_s gets SIGKILL."""
    tree = {}
    for j in jobs:
        if j.proc.poll() is None:
            tree[j.proc.pid] = [(p, _start_time(p)) for p in _descendants(j.proc.pid)]
            try:
                os.kill(j.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    t0 = time.monotonic()
    for j in jobs:
        try:
            j.proc.wait(timeout=max(0.1, grace_s - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            for pid in [j.proc.pid] + _descendants(j.proc.pid):
                _kill_if_same(pid, _start_time(pid))
            j.proc.wait()
        for pid, start in tree.get(j.proc.pid, []):      # orphans left by a killed runner
            _kill_if_same(pid, start)


def _last_error(pdir: Path) -> str | None:
    try:
        lines = (pdir / "sweep-point.log").read_text(errors="replace").strip().splitlines()
    except OSError:
        return None
    for ln in reversed(lines):
        if "error" in ln.lower():
            return ln.strip()[:500]
    return lines[-1][:500] if lines else None


def run_sweep(spec: SweepSpec, sweep_dir: str | Path | None = None, cores: int | None = None,
              only: list[str] | None = None, progress: bool = True, python: str = sys.executable,
              launcher: str | None = None, poll_s: float = 1.0,
              profile: LiggghtsProfile | None = None) -> SweepResult:
    """Run every unfinished point, at most cores // procs_per_point at a time, one progress bar.

    Each point runs with point_profile(spec, profile, launcher): `profile` (None: resolve_profile())
    on procs_per_point ranks, its launcher replaced by `launcher` if given.

    Complete points are skipped; incomplete folders (failed, interrupted, killed) are moved to
    NAME.failed-N and re-run.  Ctrl-C / SIGTERM stop the running points cleanly (their folders say
    'interrupted') and re-raise KeyboardInterrupt.  sweep.json is rewritten after every change.
    """
    prof = point_profile(spec, profile, launcher)
    sd = prepare_sweep_dir(spec, sweep_dir or default_sweep_dir(spec))
    cores = spec.cores if cores is None else cores
    if cores < spec.procs_per_point:
        raise ConfigError(f"cores = {cores} is below procs_per_point = {spec.procs_per_point}; "
                          f"allowed [{spec.procs_per_point}, inf)")
    slots = max(1, cores // spec.procs_per_point)
    selected = spec.points if not only else [spec.point(n) for n in only]
    status: dict[str, str] = {}
    moved: dict[str, str] = {}
    todo, skipped = [], []
    for p in selected:
        pdir = sd / "points" / p.name
        st = point_status(pdir, p.cfg)
        if st in (COMPLETE, RUNNING):
            skipped.append(p.name)
            status[p.name] = st
            continue
        if st != MISSING:
            moved[p.name] = str(move_aside(pdir))
        todo.append(p)
    write_status(spec, sd)
    dts = {p.name: derive(p.cfg).dt for p in todo}
    total = sum(sim_seconds(p.cfg) for p in todo)
    bar = None
    if progress and todo:
        from tqdm import tqdm
        bar = tqdm(total=round(total, 3), desc=f"sweep {spec.name}", unit="sim-s", file=sys.stderr,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim-s "
                              "[{elapsed}<{remaining}] {postfix}")
    queue = list(todo)
    running: list[_Job] = []
    ran: list[str] = []
    extra: dict[str, dict] = {}
    done = 0
    restore_sigterm = install_sigterm_as_interrupt()
    try:
        while queue or running:
            while queue and len(running) < slots:
                p = queue.pop(0)
                proc, log = _start(p, sd, python, prof)
                running.append(_Job(p, proc, _LogTail(sd / "points" / p.name, dts[p.name]),
                                    sim_seconds(p.cfg), time.monotonic(), log))
                ran.append(p.name)
                write_status(spec, sd, extra)
            time.sleep(poll_s)
            changed = False
            for j in list(running):
                rc = j.proc.poll()
                reached = min(j.tail.sim_time(), j.total_s) if rc is None else j.total_s
                if bar is not None and reached > j.credited:
                    bar.update(reached - j.credited)
                    j.credited = reached
                if rc is None:
                    continue
                j.log.close()
                pdir = sd / "points" / j.point.name
                (pdir / LOCK).unlink(missing_ok=True)
                st = point_status(pdir, j.point.cfg)
                status[j.point.name] = st
                if st != COMPLETE:
                    extra[j.point.name] = {"error": f"exit code {rc}: {_last_error(pdir)}"}
                running.remove(j)
                done += 1
                changed = True
            if bar is not None:
                bar.set_postfix_str(f"points {done}/{len(todo)} done, {len(running)} running")
            if changed:
                write_status(spec, sd, extra)
    except KeyboardInterrupt:
        _stop(running)
        for j in running:
            j.log.close()
            (sd / "points" / j.point.name / LOCK).unlink(missing_ok=True)
            status[j.point.name] = "interrupted"
        write_status(spec, sd, extra)
        raise
    finally:
        if bar is not None:
            bar.close()
        restore_sigterm()
    doc = write_status(spec, sd, extra)
    return SweepResult(sd, status, ran, skipped, moved, doc)


# ----------------------------------------------------------------------------- cluster jobs
def emit_jobs(spec: SweepSpec, sweep_dir: str | Path, jobs_dir: str | Path | None = None,
              python: str | None = None, profile_file: str | Path | None = None) -> dict[str, Path]:
    """Write one command per point (commands.txt) and a SLURM job-array script; submit nothing.

    Each command runs one point through `pygrind sweep --only NAME`, so a job skips a complete point,
    moves an incomplete one aside and updates sweep.json under a file lock like the local runner.
    The job resolves its LIGGGHTS profile where it runs (profile_file if given, else the user's
    profile file and environment there), with [cluster] launcher as its launcher.
    """
    sd = prepare_sweep_dir(spec, sweep_dir).resolve()
    jd = Path(jobs_dir) if jobs_dir else sd / "jobs"
    jd.mkdir(parents=True, exist_ok=True)
    (jd / "logs").mkdir(exist_ok=True)
    py = python or spec.cluster.get("python") or sys.executable
    if not spec.source_path:
        raise UserError("emit_jobs needs a sweep loaded from a file (load_sweep)")
    sweep_file = spec.source_path
    lines = []
    for p in spec.points:
        cmd = [py, "-m", "pygrind.cli.sweep", "sweep", str(sweep_file), "--out", str(sd), "--only", p.name,
               "--cores", str(spec.procs_per_point), "--np", str(spec.procs_per_point), "--no-progress"]
        if spec.quick:
            cmd.append("--quick")
        for k, v in spec.base_overrides.items():
            cmd += ["--set", f"{k}={json.dumps(v)}"]
        if spec.cluster.get("launcher"):
            cmd += ["--launcher", spec.cluster["launcher"]]
        if profile_file is not None:
            cmd += ["--profile", str(Path(profile_file).resolve())]
        lines.append(" ".join(shlex.quote(c) for c in cmd))
    atomic_write_text(jd / "commands.txt", "\n".join(lines) + "\n")
    atomic_write_text(jd / "points.txt", "".join(f"{i}\t{p.name}\n" for i, p in enumerate(spec.points)))
    n = len(spec.points)
    throttle = spec.cluster.get("max_parallel", 0)
    sb = ["#!/bin/bash",
          f"# pygrind sweep {spec.name}: one array task per point ({n} points); submit with: sbatch {jd / 'sweep_array.sbatch'}",
          f"#SBATCH --job-name=pg-{spec.name}"[:60],
          f"#SBATCH --array=0-{n - 1}" + (f"%{throttle}" if throttle else ""),
          f"#SBATCH --ntasks={spec.procs_per_point}",
          f"#SBATCH --output={jd / 'logs'}/%x-%A_%a.out"]
    sb += [f"#SBATCH {opt}" for opt in spec.cluster.get("sbatch", [])]
    sb += ["set -euo pipefail", f"cd {shlex.quote(str(sd))}",
           f'CMD=$(sed -n "$((SLURM_ARRAY_TASK_ID + 1))p" {shlex.quote(str(jd / "commands.txt"))})',
           'echo "task $SLURM_ARRAY_TASK_ID: $CMD"', 'eval "$CMD"', ""]
    atomic_write_text(jd / "sweep_array.sbatch", "\n".join(sb))
    os.chmod(jd / "sweep_array.sbatch", 0o755)
    return {"commands": jd / "commands.txt", "points": jd / "points.txt", "sbatch": jd / "sweep_array.sbatch"}
