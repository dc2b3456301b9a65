"""Operating condition of one ball-mill DEM run: typed, validated, TOML round-trip.

Every default is the thesis base case (Lee 2022, Tables 3.1 and 3.2, §3.1):
200 mm x 160 mm mill, 8 trapezoid lifters 12 mm high, 70 % of critical speed,
25.4 mm balls at J = 0.2, rock at U = 0.5 fed as one sqrt(2) class whose top
size is 6.675 mm.

Interface units follow the thesis (mm, MPa, g/cm3, s); everything is converted
to SI by the derived-quantity functions in :mod:`pygrind.quantities`.

Usage::

    cfg = MillConfig()                         # thesis base case
    cfg = load_config("cond.toml", overrides=["mill.speed_fraction=0.5"])
    print(dump_toml(cfg))
"""
from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .errors import ConfigError, UserError
from .fileio import read_regular
from .validation import Bound, check, check_type, shown, unit_of


class ConfigWarning(UserWarning):
    """A condition file holds something pygrind ignores (the former [run] section), or nothing at
    all (an empty file: the defaults)."""


# --------------------------------------------------------------------------
# Sections.  Each field has metadata: doc (with unit) and an allowed range
# "lo", "hi" with "lo_open"/"hi_open" flags.  Validation reads them.
# --------------------------------------------------------------------------

def _f(default, doc, lo=None, hi=None, lo_open=False, hi_open=False, choices=None):
    return field(default=default, metadata=dict(doc=doc, lo=lo, hi=hi, lo_open=lo_open,
                                                hi_open=hi_open, choices=choices))


@dataclass
class Mill:
    diameter_mm: float = _f(200.0, "inner mill diameter D (mm), Table 3.1", 20.0, 10000.0)
    length_mm: float = _f(160.0, "inner mill length L (mm), Table 3.1", 5.0, 10000.0)
    speed_fraction: float = _f(0.70, "rotational speed as a fraction of critical, phi_r (-), Eq. 3.2",
                               0.0, 1.0, True, True)
    n_lifters: int = _f(8, "number of equally spaced trapezoid lifters (-), §3.1", 0, 64)
    lifter_height_mm: float = _f(12.0, "lifter height (mm); 8, 12 and 16 mm in §3.4.6", 0.0, None)
    lifter_half_angle_deg: float = _f(1.8, "half-angle spanned by the lifter base at the shell (deg), Fig. 3.1",
                                      0.0, 20.0, True)
    lifter_top_ratio: float = _f(0.8, "lifter top width / base width (-), Fig. 3.1", 0.0, 1.0, True)
    shell_wall: str = _f("cylinder", "the drum shell in LIGGGHTS: 'cylinder' (an exact turning cylinder, "
                         "LIGGGHTS' primitive wall; the end caps and lifters are meshes) or 'facets' (a still "
                         "polygonal mesh with the drum's surface velocity, over whose facet corners the charge "
                         "slides; slower, kept for comparison: docs/performance.md)",
                         choices=("cylinder", "facets"))
    mesh_max_edge_mm: float = _f(8.0, "longest triangle edge along the shell circumference and the lifter "
                                 "profile (mm); the shell polygon (the end caps' rim; the whole shell with "
                                 "shell_wall = 'facets') deviates R(1-cos(pi/n)) from the circle",
                                 1.0, 100.0)
    mesh_cap_edge_mm: float = _f(40.0, "target triangle edge inside the end caps (mm); LIGGGHTS' wall cost "
                                 "grows with the triangle count", 1.0, 200.0)
    mesh_axial_edge_mm: float = _f(40.0, "longest triangle edge along the drum axis (mm); LIGGGHTS refuses "
                                   "long thin triangles (LIGGGHTS-NOTES)", 1.0, 1000.0)


@dataclass
class Balls:
    diameter_mm: float = _f(25.4, "ball diameter d (mm), Table 3.1", 1.0, None)
    filling_J: float = _f(0.20, "formal ball filling J (-): ball bed volume / mill volume, Table 3.1",
                          0.0, 1.0, True, True)
    density_g_cm3: float = _f(7.8, "steel density (g/cm3), Table 3.2", 0.5, 25.0)
    youngs_modulus_MPa: float = _f(2000.0, "steel Young's modulus (MPa), Table 3.2 (about 1/100 of real)",
                                   5.0, 1e6)
    poisson: float = _f(0.2, "steel Poisson's ratio (-), Table 3.2", 0.0, 0.5, False, True)


@dataclass
class Rock:
    top_size_mm: float = _f(6.675, "top size of the single sqrt(2) feed class (mm); 3.34-9.44 in §3.1",
                            0.1, None)
    n_sizes: int = _f(5, "sizes the feed class is split into, at ratios 2^(-0.1 k) (-), §3.1", 1, 10)
    filling_U: float = _f(0.50, "formal powder filling U (-): powder bed volume / ball-bed voids, Table 3.1",
                          0.0, 2.0, True, False)
    density_g_cm3: float = _f(3.5, "rock density (g/cm3), Table 3.2", 0.5, 25.0)
    youngs_modulus_MPa: float = _f(500.0, "rock Young's modulus (MPa), Table 3.2 (about 1/100 of real)",
                                   5.0, 1e6)
    poisson: float = _f(0.2, "rock Poisson's ratio (-), Table 3.2", 0.0, 0.5, False, True)


@dataclass
class Contact:
    restitution_rock_rock: float = _f(0.3, "coefficient of restitution rock-rock (-), Table 3.2", 0.0, 1.0, True, True)
    restitution_rock_steel: float = _f(0.5, "coefficient of restitution rock-steel, also rock-wall (-), Table 3.2",
                                       0.0, 1.0, True, True)
    restitution_steel_steel: float = _f(0.8, "coefficient of restitution steel-steel, also ball-wall (-), "
                                        "Table 3.2", 0.0, 1.0, True, True)
    friction: float = _f(0.5, "Coulomb friction coefficient mu_f (-), Table 3.2", 0.0, 10.0)
    rolling_friction: float = _f(0.02, "rolling friction coefficient mu_r (-), Eq. 2.49, Table 3.2", 0.0, 1.0)
    kt_over_kn: float = _f(2.0 / 7.0, "tangential / normal spring stiffness (-); 2/7 makes the tangential "
                           "and normal oscillation periods of a sphere equal, so Eq. 3.3's time step "
                           "covers both", 0.0, 1.0, True)
    ct_over_cn: float = _f(1.0, "tangential / normal damping coefficient (-); 1 as in the thesis "
                           "(Tsuji et al. 1992, §2.2)", 0.0, 1.0)


@dataclass
class Packing:
    ball_bed_porosity: float = _f(0.4, "porosity of the ball bed used in the definition of J and U (-), "
                                  "Austin et al. 1984", 0.0, 1.0, True, True)
    powder_bed_porosity: float = _f(0.4, "porosity of the powder bed used in the definition of U (-)",
                                    0.0, 1.0, True, True)


@dataclass
class Simulation:
    dt_fraction: float = _f(1.0 / 30.0, "time step / shortest contact duration (-), Eq. 3.3 and §3.2",
                            1e-3, 0.2)
    settle_time_s: float = _f(0.6, "free fall and settling before the drum turns (s), §3.3 stage 1", 0.05, 60.0)
    stabilization_time_s: float = _f(5.0, "rotation time before energies count (s), §3.3 (thesis: 5 s)",
                                     0.0, 600.0)
    record_time_s: float = _f(5.0, "rotation time during which collision energies are recorded (s)",
                              0.0, 3600.0, True)
    snapshot_interval_s: float = _f(0.5, "interval between particle snapshots (s)", 0.001, 100.0)
    thermo_interval_s: float = _f(0.02, "interval between thermo lines (progress, speeds, torque) (s)",
                                  1e-4, 10.0)
    seed: int = _f(4242, "seed of particle insertion (-), a prime above 10000 is derived from it", 1, 2**31 - 1)


@dataclass
class Energy:
    mode: str = _f("default", "collision energy extraction: 'default' (sampled, reconstructed), "
                   "'reference' (every step, slow) or 'off'", choices=("default", "reference", "off"))
    samples_per_contact: float = _f(6.0, "dump samples per shortest contact duration in default mode (-)",
                                    1.0, 60.0)
    kinematics: bool = _f(True, "also dump every atom's position and velocity at the contact samples: they "
                          "give the tangential speed of sliding contacts, which the forces hide (accuracy "
                          "and cost: docs/validation.md, design measurements)")
    wall_share_rock: float = _f(1.0, "fraction of rock-wall dissipation given to the rock (-): the liner "
                                "does not break, so all of it", 0.0, 1.0)
    ball_share_rock: float = _f(0.9, "fraction of ball-rock dissipation given to the rock (-), §3.3 "
                                "(Cleary et al. 2018)", 0.0, 1.0)


@dataclass
class MillConfig:
    """One operating condition: mill, media, rock, contact law, packing, simulation, energy extraction.

    Machine settings (executable, launcher, ranks, progress bars) are not part of it: they live in the
    LIGGGHTS profile (:mod:`pygrind.engine.profile`)."""
    name: str = _f("base", "name of the condition (letters, digits, '-', '_', '.')")
    mill: Mill = field(default_factory=Mill)
    balls: Balls = field(default_factory=Balls)
    rock: Rock = field(default_factory=Rock)
    contact: Contact = field(default_factory=Contact)
    packing: Packing = field(default_factory=Packing)
    sim: Simulation = field(default_factory=Simulation)
    energy: Energy = field(default_factory=Energy)

    def validate(self) -> "MillConfig":
        validate(self)
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **sections) -> "MillConfig":
        """Copy with sections or fields changed: cfg.replace(mill={'speed_fraction': 0.5})."""
        d = self.to_dict()
        for k, v in sections.items():
            if k not in d:
                raise ConfigError(f"unknown section {k!r}; allowed: name, {', '.join(SECTION_CLASSES)}")
            if isinstance(v, dict):
                d[k].update(v)
            else:
                d[k] = v
        return from_dict(d)


SECTIONS = {f.name: f.type for f in fields(MillConfig) if f.name != "name"}
SECTION_CLASSES = {"mill": Mill, "balls": Balls, "rock": Rock, "contact": Contact, "packing": Packing,
                    "sim": Simulation, "energy": Energy}

NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]{1,64}\Z")


def field_bound(f: dataclasses.Field) -> Bound | None:
    """The allowed range or choices of a section field, from its metadata (None: no restriction
    beyond its type)."""
    md = f.metadata
    if md.get("choices"):
        return Bound(choices=tuple(md["choices"]))
    if md.get("lo") is None and md.get("hi") is None:
        return None
    return Bound(md["lo"], md["hi"], md["lo_open"], md["hi_open"], integer=f.type in (int, "int"),
                 unit=unit_of(f.name))


def _check_range(where: str, value, f: dataclasses.Field) -> None:
    bound = field_bound(f)
    if bound is not None:
        check(where, value, bound, ConfigError)


def validate(cfg: MillConfig) -> None:
    """Check every field's range and the cross-field rules; raise ConfigError naming the field."""
    if not NAME_RE.match(cfg.name) or cfg.name in (".", ".."):
        raise ConfigError(f"name = {shown(cfg.name)}: allowed are 1-64 letters, digits, '-', '_', '.' (not . or ..)")
    for sname, cls in SECTION_CLASSES.items():
        sec = getattr(cfg, sname)
        for f in fields(cls):
            _check_range(f"{sname}.{f.name}", getattr(sec, f.name), f)
    m, b, r = cfg.mill, cfg.balls, cfg.rock
    R = m.diameter_mm / 2
    if m.lifter_height_mm >= R:
        raise ConfigError(f"mill.lifter_height_mm = {m.lifter_height_mm} must be below the mill radius "
                          f"{R} mm; allowed [0, {R})")
    if b.diameter_mm >= min(m.diameter_mm - 2 * m.lifter_height_mm, m.length_mm):
        raise ConfigError(f"balls.diameter_mm = {b.diameter_mm} does not fit the mill; allowed "
                          f"(1, {min(m.diameter_mm - 2 * m.lifter_height_mm, m.length_mm)})")
    if r.top_size_mm >= b.diameter_mm:
        raise ConfigError(f"rock.top_size_mm = {r.top_size_mm} must be smaller than the balls "
                          f"(balls.diameter_mm = {b.diameter_mm}); allowed [0.1, {b.diameter_mm})")
    if m.n_lifters * 2 * m.lifter_half_angle_deg >= 360:
        raise ConfigError(f"mill.n_lifters = {m.n_lifters} lifters of base "
                          f"2 x {m.lifter_half_angle_deg} deg overlap; allowed n_lifters < "
                          f"{int(180 / m.lifter_half_angle_deg)}")
    if m.shell_wall == "cylinder" and cfg.energy.mode != "off" and not cfg.energy.kinematics:
        raise ConfigError("energy.kinematics = false: the contacts with the shell cylinder (mill.shell_wall = "
                          "'cylinder') are rebuilt from the atoms dump; allowed with mill.shell_wall = 'facets' "
                          "only")


def _parse_number(text: str, typ: type):
    """A number from --set text (an int if typ is int and the text is one); the text itself if
    it is not a number, for the caller to refuse."""
    for t in ((int, float) if typ is int else (float,)):
        try:
            return t(text)
        except ValueError:
            pass
    return text


def _type_of(typ) -> type:
    return {"float": float, "int": int, "str": str, "bool": bool}.get(typ, typ) if isinstance(typ, str) else typ


def _from_text(text: str, typ):
    """A --set value's text as the field's type would take it: true/false (yes/no, 1/0) for a
    bool, a number for a number; the text itself otherwise (then refused by :func:`_coerce`)."""
    typ = _type_of(typ)
    if typ is bool and text.lower() in ("true", "false", "1", "0", "yes", "no"):
        return text.lower() in ("true", "1", "yes")
    if typ in (int, float):
        return _parse_number(text, typ)
    return text


def _coerce(where: str, value, typ):
    """value as the field's type: a bool only from a bool, a number only from a number (a string
    in a condition file is refused: "200" is not 200), a string only from a string."""
    typ = _type_of(typ)
    if typ is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where} = {shown(value)}: expected true or false")
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {shown(value)}: expected a number")
        return float(value)
    if typ is int:
        v = int(value) if isinstance(value, float) and value.is_integer() else value   # 3.0; never nan or inf
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{where} = {shown(value)}: expected an integer")
        return v
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {shown(value)}: expected a string")
        if any(c in value for c in "\n\r\0&;$`|<>\\\"'#"):
            raise ConfigError(f"{where} = {shown(value)}: newlines, quotes, '#', '&', ';', '$', '`', '|', "
                              f"'<', '>' and '\\' are not allowed")
        return value
    raise ConfigError(f"{where}: unsupported type {typ}")


#: keys of the former [run] section that are machine settings, and where they are set now
_RUN_MACHINE_KEYS = {"n_procs": "n_ranks / PYGRIND_NP / --np", "progress": "progress / --no-progress",
                     "extractor_core": "extractor_core"}
#: keys of the former [run] section that name a program to execute: never taken from a condition
_RUN_PROGRAM_KEYS = {"launcher": "launcher / PYGRIND_LAUNCHER", "liggghts": "executable / PYGRIND_LIGGGHTS"}
_PROFILE_HINT = "the LIGGGHTS profile (~/.config/pygrind/profile.toml [liggghts], --profile FILE)"


def changed_fields(base: dict[str, Any], other: dict[str, Any],
                   skip: tuple[str, ...] = ()) -> list[tuple[str, Any, Any]]:
    """('section.field', base value, other value) of every condition field in which two condition
    dicts (``MillConfig.to_dict()`` or a run summary's ``condition``) differ, in other's order; the
    sections named in skip and the top-level name are left out."""
    return [(f"{sec}.{k}", base.get(sec, {}).get(k), v) for sec, tab in other.items()
            if isinstance(tab, dict) and sec not in skip for k, v in tab.items() if base.get(sec, {}).get(k) != v]


def legacy_run_section(section) -> list[str]:
    """Warnings for a condition's former [run] section, which is ignored: its machine settings belong
    to the LIGGGHTS profile, and a program named in a condition file is never executed."""
    keys = list(section) if isinstance(section, dict) else []
    msgs = []
    machine = [k for k in keys if k not in _RUN_PROGRAM_KEYS]
    if machine:
        where = "; ".join(f"{k} -> {_RUN_MACHINE_KEYS[k]}" for k in machine if k in _RUN_MACHINE_KEYS)
        msgs.append(f"condition [run] {', '.join(machine)} ignored: machine settings are not part of a "
                    f"condition any more; set them in {_PROFILE_HINT}" + (f" ({where})" if where else ""))
    program = [k for k in keys if k in _RUN_PROGRAM_KEYS]
    if program:
        msgs.append(f"condition [run] {', '.join(program)} ignored: pygrind never executes a program named "
                    f"in a condition file; set it in {_PROFILE_HINT} "
                    f"({'; '.join(f'{k} -> {_RUN_PROGRAM_KEYS[k]}' for k in program)})")
    return msgs


def from_dict(d: dict[str, Any]) -> MillConfig:
    """Build and validate a MillConfig from nested dicts; unknown keys are errors. A former [run]
    section (conditions and run folders written before the LIGGGHTS profile) is ignored with a
    ConfigWarning (:func:`legacy_run_section`)."""
    if not isinstance(d, dict):
        raise ConfigError("configuration must be a table")
    kwargs: dict[str, Any] = {}
    for key, val in d.items():
        if key == "name":
            kwargs["name"] = _coerce("name", val, str)
            continue
        if key == "run":
            for msg in legacy_run_section(val):
                warnings.warn(msg, ConfigWarning, stacklevel=2)
            continue
        if key not in SECTION_CLASSES:
            raise ConfigError(f"unknown section [{key}]; allowed: name, {', '.join(SECTION_CLASSES)}")
        cls = SECTION_CLASSES[key]
        if not isinstance(val, dict):
            raise ConfigError(f"[{key}] must be a table")
        known = {f.name: f for f in fields(cls)}
        sec = {}
        for k, v in val.items():
            if k not in known:
                raise ConfigError(f"unknown key {key}.{k}; allowed: {', '.join(known)}")
            sec[k] = _coerce(f"{key}.{k}", v, known[k].type)
        kwargs[key] = cls(**sec)
    cfg = MillConfig(**kwargs)
    validate(cfg)
    return cfg


def parse_override(text: str) -> tuple[str, str, Any]:
    """'mill.speed_fraction=0.5' -> ('mill', 'speed_fraction', '0.5')."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, value = text.split("=", 1)
    parts = key.strip().split(".")
    if key.strip() == "name":
        return "", "name", value.strip()
    if len(parts) != 2:
        raise ConfigError(f"--set {text!r}: expected section.key=value, e.g. mill.speed_fraction=0.5")
    return parts[0], parts[1], value.strip()


def apply_overrides(d: dict[str, Any], overrides: list[str] | None) -> dict[str, Any]:
    d = copy.deepcopy(d)
    for ov in overrides or []:
        sec, key, value = parse_override(ov)
        if sec == "":
            d["name"] = value
            continue
        if sec == "run":
            raise ConfigError(f"--set {ov!r}: machine settings are not part of the condition any more; "
                              f"use --np N, --no-progress or {_PROFILE_HINT}")
        if sec not in SECTION_CLASSES:
            raise ConfigError(f"--set {ov!r}: unknown section {sec!r}; allowed: {', '.join(SECTION_CLASSES)}")
        known = {f.name: f for f in fields(SECTION_CLASSES[sec])}
        if key not in known:
            raise ConfigError(f"--set {ov!r}: unknown key {sec}.{key}; allowed: {', '.join(sorted(known))}")
        d.setdefault(sec, {})[key] = _from_text(value, known[key].type)
    return d


#: largest condition file read (bytes): a condition is a few kB; more is not a condition file
MAX_CONFIG_BYTES = 1 << 20


def read_config_text(path: str | Path, what: str = "configuration file", limit: int = MAX_CONFIG_BYTES,
                     error: type[UserError] = ConfigError) -> str:
    """The UTF-8 text of a small TOML file, read with a bounded read; error (ConfigError) naming
    the file if it is missing, not a regular file (a folder, a device such as /dev/zero, a FIFO),
    larger than limit bytes, or not UTF-8 text (binary, UTF-16)."""
    p = Path(path)
    data = read_regular(p, what, limit, error)
    if b"\0" in data:
        raise error(f"{what} {p} is not a text file (it holds NUL bytes; UTF-16 or binary?); "
                    f"save it as UTF-8 TOML")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{what} {p} is not UTF-8 text (byte {e.start}); save it as UTF-8 TOML") from None


def parse_toml(text: str, where: str, error: type[UserError] = ConfigError) -> dict[str, Any]:
    """tomllib.loads(text); error naming where if it is not TOML or nested too deeply to parse."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{where}: invalid TOML: {e}") from None
    except RecursionError:
        raise error(f"{where}: invalid TOML: nested too deeply") from None


def read_toml(path: str | Path, what: str = "configuration file", error: type[UserError] = ConfigError) -> dict:
    """The table of a small TOML file (:func:`read_config_text`, :func:`parse_toml`)."""
    return parse_toml(read_config_text(path, what, error=error), str(path), error)


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> MillConfig:
    """Defaults, then the TOML file (if any; :func:`read_config_text`), then `--set` overrides.
    An empty file is the defaults (a ConfigWarning says so)."""
    d: dict[str, Any] = {}
    if path is not None:
        p = Path(check_type("path", path, (str, Path), "the path of a condition TOML"))
        d = read_toml(p)
        if not d:
            warnings.warn(f"{p} is empty (no TOML key): using the defaults (thesis base case)", ConfigWarning,
                          stacklevel=2)
    if overrides is not None:
        for o in check_type("overrides", overrides, (list, tuple), "a list of 'section.key=value'"):
            check_type("overrides", o, str, "'section.key=value' strings")
    return from_dict(apply_overrides(d, overrides))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, float):
        return repr(v)
    return str(v)


def dump_toml(cfg: MillConfig | None = None, comments: bool = True) -> str:
    """A complete TOML text of cfg (defaults if None), each key commented with its meaning and range."""
    cfg = cfg or MillConfig()
    out = ["# pygrind operating condition (defaults: Lee 2022 thesis base case, Tables 3.1-3.2)",
           f"name = {_toml_value(cfg.name)}", ""]
    for sname, cls in SECTION_CLASSES.items():
        out.append(f"[{sname}]")
        sec = getattr(cfg, sname)
        for f in fields(cls):
            if comments:
                md = f.metadata
                rng = ""
                if md.get("lo") is not None or md.get("hi") is not None:
                    lb = "(" if md["lo_open"] else "["
                    rb = ")" if md["hi_open"] else "]"
                    rng = f"  range {lb}{md['lo'] if md['lo'] is not None else '-inf'}, " \
                          f"{md['hi'] if md['hi'] is not None else 'inf'}{rb}"
                if md.get("choices"):
                    rng = "  one of " + ", ".join(md["choices"])
                out.append(f"# {md['doc']}{rng}")
            out.append(f"{f.name} = {_toml_value(getattr(sec, f.name))}")
        out.append("")
    return "\n".join(out)
