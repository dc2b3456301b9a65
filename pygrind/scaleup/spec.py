"""Sweep files: parsing, validation, the points and their references, ``[cluster]`` options.

Sweep file (TOML)::

    name = "J"                          # letters, digits, '-', '_', '.'
    base = "base.toml"                  # a condition TOML (relative to the sweep file) or inline tables:
    # [base.sim]  settle_time_s = 0.6 ...
    lifters = [8, 12, 16]               # optional: mill.lifter_height_mm of every point (mm)
    grid = "product"                    # "product" (default) or "zip" over the [vary] lists
    cores = 2                           # core budget of a local `pygrind sweep`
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
    [cluster]                           # SLURM job array (--emit-jobs, --submit; docs/cluster.md)
    partition = "compute"               # #SBATCH --partition
    account = "grinding"                # #SBATCH --account
    time = "02:00:00"                   # #SBATCH --time per point (minutes, [D-]HH:MM[:SS], ...)
    modules = ["openmpi/4.1", "liggghts/3.8"]   # `module load` before the point runs
    max_parallel = 0                    # job-array throttle (%N; 0: none)

Instead of [vary], ``points = [{"balls.filling_J" = 0.2}, ...]`` lists the overrides of each point.

A sweep file names no program: the LIGGGHTS executable and launcher (``srun -n {n}`` on a cluster)
come only from the LIGGGHTS profile (:mod:`pygrind.engine.profile`: the user's profile file, the
environment, the command line), and every ``[cluster]`` value is checked against a strict pattern
before it is written into a job script.  The condition files never carry machine settings.
"""
from __future__ import annotations

import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import NAME_RE, SECTION_CLASSES, ConfigError, MillConfig, from_dict, parse_toml, read_config_text, read_toml
from ..errors import UserError
from ..validation import check, choice, integer, interval, is_number, shown

LIFTER_KEY = "mill.lifter_height_mm"
#: most points of a sweep (every one is a DEM run): a larger grid is refused before it is built
MAX_POINTS = 1000
ALIASES = {"balls.filling_J": "J", "rock.filling_U": "U", "mill.diameter_mm": "Dmm", "balls.diameter_mm": "dmm",
           "mill.speed_fraction": "phi", LIFTER_KEY: "lift", "mill.lifter_half_angle_deg": "ang"}
DEFAULT_QUICK = {"sim.settle_time_s": 0.5, "sim.stabilization_time_s": 1.5, "sim.record_time_s": 2.0}
DEFAULT_ANALYSIS = {"xE0": [0.0, 2.0, 6.0], "Eb": [8.1, 16.2], "c": "dry", "reference_lifter_mm": 12.0}
TOP_KEYS = {"name", "base", "lifters", "grid", "cores", "procs_per_point", "vary", "points", "reference",
            "quick", "analysis", "cluster"}

#: [cluster] keys and the pattern each value must match (whole string)
CLUSTER_PATTERNS = {
    "partition": re.compile(r"^[A-Za-z0-9_.\-]{1,64}(,[A-Za-z0-9_.\-]{1,64}){0,15}\Z"),
    "account": re.compile(r"^[A-Za-z0-9_.\-]{1,64}\Z"),
    # SLURM's --time: minutes, minutes:seconds, hours:minutes:seconds, days-hours[:minutes[:seconds]]
    "time": re.compile(r"^(\d{1,7}-\d{1,2}(:\d{2}){0,2}|\d{1,7}(:\d{2}){0,2})\Z"),
    "module": re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+\-/]{0,127}\Z"),
}
CLUSTER_KEYS = ("partition", "account", "time", "modules", "max_parallel")
#: keys a [cluster] table may not have, and why
CLUSTER_REFUSED = {
    "launcher": "the LIGGGHTS launcher (e.g. 'srun -n {n}') is a program: it comes from the LIGGGHTS "
                "profile (launcher in ~/.config/pygrind/profile.toml, PYGRIND_LAUNCHER or --launcher)",
    "python": "the Python of the jobs is the one running `pygrind sweep` (or --python on the command line)",
    "executable": "the LIGGGHTS executable comes from the LIGGGHTS profile (executable, PYGRIND_LIGGGHTS)",
    "sbatch": "free-form sbatch options do not reach sbatch from a sweep file; use partition, account, "
              "time, modules and max_parallel, other options through the submitting shell's SBATCH_* "
              "environment (e.g. SBATCH_QOS)",
}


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


def apply_overrides(d: dict, overrides: dict[str, Any], where: str) -> dict:
    """A copy of the condition dict d with 'section.key' = value overrides set (keys checked)."""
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
        return read_toml(p, f"base = {shown(raw)}: condition file")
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
    if not isinstance(name, str) or not NAME_RE.match(name) or name in (".", ".."):
        raise ConfigError(f"sweep name = {shown(name)}: allowed are 1-64 letters, digits, '-', '_', '.'")
    cores = check("cores", data.get("cores", 2), integer(1, 100000), ConfigError)
    ppp = check("procs_per_point", data.get("procs_per_point", 1), integer(1, 4096), ConfigError)
    if ppp > cores:
        raise ConfigError(f"procs_per_point = {ppp} exceeds cores = {cores}; allowed [1, {cores}]")
    cluster = parse_cluster(data.get("cluster", {}))
    base = _sweep_base(data, sp, quick, base_overrides)
    rows, keys = _point_rows(data)
    vary_keys = [k for k in keys if k != LIFTER_KEY]
    ref = _reference(data, rows, vary_keys)
    points = _build_points(rows, base, name)
    _assign_references(points, ref)
    return SweepSpec(name, points, vary_keys, dict(ref), sorted({p.lifter_mm for p in points}), cores, ppp,
                     quick, _analysis(data), cluster, source, str(sp.resolve()) if sp else "",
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
    base = apply_overrides(base, base_overrides or {}, "--set")
    return apply_overrides(base, quick_ov, "[quick]") if quick else base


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
            _check_count("[vary] (zip)", len(lists[0]) * len(lifters or [0]))
            combos = list(zip(*lists))
        else:
            _check_count("[vary] (product)", math.prod(len(x) for x in lists) * len(lifters or [0]))
            combos = list(itertools.product(*lists))
        rows = [dict(zip(keys, c)) for c in combos]
    elif "points" in data:
        rows = data["points"]
        if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
            raise ConfigError("points must be a non-empty list of tables of 'section.key' = value")
        _check_count("points", len(rows) * len(lifters or [0]))
        keys = list(dict.fromkeys(k for r in rows for k in r))
        for k in keys:
            _split_key("points", k)
    else:
        rows, keys = [{}], []
    if lifters is not None:
        rows = [{**r, LIFTER_KEY: h} for h in lifters for r in rows]
    return rows, keys


def _check_count(where: str, n: int) -> None:
    """ConfigError if a sweep would have more than MAX_POINTS points (checked before any is built)."""
    if n > MAX_POINTS:
        raise ConfigError(f"{where}: the sweep has {n} points (lifters included); allowed at most {MAX_POINTS}")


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
    """One validated MillConfig per row (named SWEEP-POINT), duplicates refused.  A point's name is
    its folder's name (points/NAME), so it must be a plain name (letters, digits, '-', '_', '.')."""
    points: list[Point] = []
    seen: set[str] = set()
    for r in rows:
        pname = point_name(r)
        if not NAME_RE.match(pname) or pname in (".", ".."):
            raise ConfigError(f"point {pname!r} (overrides {r}): a point's name, made of its keys and values, "
                              f"must be 1-64 letters, digits, '-', '_', '.'")
        if pname in seen:
            raise ConfigError(f"two points have the same overrides {r}")
        seen.add(pname)
        d = apply_overrides(base, r, f"point {pname}")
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
            raise ConfigError(f"[analysis] unknown key {shown(k)}; allowed: {', '.join(DEFAULT_ANALYSIS)}")
        analysis[k] = v
    for k in ("xE0", "Eb"):
        vals = _number_list(f"analysis.{k}", analysis[k])
        analysis[k] = [float(check(f"analysis.{k}", x, interval("(-inf, inf)"), ConfigError)) for x in vals]
    c = analysis["c"]
    if not (c in ("dry", "wet") or is_number(c)):
        raise ConfigError(f"analysis.c = {shown(c)}: allowed 'dry', 'wet' or a number")
    if is_number(c):
        check("analysis.c", c, interval("(0, inf)"), ConfigError)
    check("analysis.reference_lifter_mm", analysis["reference_lifter_mm"], interval("(0, inf) mm"), ConfigError)
    return analysis


def parse_cluster(cluster) -> dict:
    """[cluster] checked: partition, account, time, modules each matched against a strict pattern
    (CLUSTER_PATTERNS), max_parallel an integer; a key naming a program (launcher, python, ...) or
    free-form sbatch options is refused with where that setting comes from instead."""
    if not isinstance(cluster, dict):
        raise ConfigError("[cluster] must be a table")
    for k in cluster:
        if k in CLUSTER_REFUSED:
            raise ConfigError(f"[cluster] {k} is not allowed in a sweep file (a sweep file names no program "
                              f"and passes no text to a shell): {CLUSTER_REFUSED[k]}")
        if k not in CLUSTER_KEYS:
            raise ConfigError(f"[cluster] unknown key {k!r}; allowed: {', '.join(CLUSTER_KEYS)}")
    out: dict[str, Any] = {}
    for k in ("partition", "account", "time"):
        if k in cluster:
            v = cluster[k]
            if not isinstance(v, str) or not CLUSTER_PATTERNS[k].match(v):
                raise ConfigError(f"cluster.{k} = {v!r}: allowed {_ALLOWED[k]}")
            out[k] = v
    if "modules" in cluster:
        mods = cluster["modules"]
        if not isinstance(mods, list) or len(mods) > 32:
            raise ConfigError(f"cluster.modules = {mods!r}: expected a list of at most 32 module names")
        for m in mods:
            if not isinstance(m, str) or not CLUSTER_PATTERNS["module"].match(m) or ".." in m:
                raise ConfigError(f"cluster.modules: {m!r}: allowed {_ALLOWED['module']}")
        out["modules"] = list(mods)
    if "max_parallel" in cluster:
        out["max_parallel"] = check("cluster.max_parallel", cluster["max_parallel"], integer(0, 100000), ConfigError)
    return out


_ALLOWED = {"partition": "partition names of letters, digits, '_', '.', '-' (comma-separated for several)",
            "account": "an account name of letters, digits, '_', '.', '-'",
            "time": "a SLURM time limit: MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS",
            "module": "a module name of letters, digits, '_', '.', '+', '-', '/' (e.g. 'openmpi/4.1.5')"}


def load_sweep(path: str | Path, quick: bool = False, base_overrides: dict[str, Any] | None = None) -> SweepSpec:
    """Read and validate a sweep file (:func:`parse_sweep`)."""
    p = Path(path)
    text = read_config_text(p, "sweep file")
    return parse_sweep(parse_toml(text, str(p)), p, quick, base_overrides, text)


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """--set section.key=value (value parsed as TOML if it can be, else as a string)."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ConfigError(f"--set {it!r}: expected section.key=value")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"x = {v.strip()}")["x"]
        except (tomllib.TOMLDecodeError, RecursionError):
            out[k.strip()] = v.strip()
    return out


def default_sweep_dir(spec: SweepSpec, root: str | Path = "sweeps") -> Path:
    """sweeps/NAME, or sweeps/NAME-quick for a --quick sweep."""
    return Path(root) / (spec.name + ("-quick" if spec.quick else ""))
