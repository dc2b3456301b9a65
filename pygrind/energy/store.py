"""`energy.h5`: per-particle collision-energy histories of one run (either engine).

Layout (h5py; every dataset 1-D, one row per particle or per event)::

    /particles/  id (int64), type (int32), kind (int8: 0 rock, 1 ball),
                 size_class (int32: 0 = top size, -1 for balls), diameter_m, mass_kg
    /events/     time-ordered by t_start_s; one row per (contact episode, receiving rock):
                 particle_id (int64)      receiving rock
                 partner_id (int64)       other particle, -1 for the drum wall
                 partner_kind (int8)      0 rock, 1 ball, 2 wall
                 t_start_s, t_end_s       contact start and end (simulation time)
                 e_normal_J               normal damping work of the whole contact, Eq. (3.4)
                 e_tangential_J           tangential dissipation (viscous + friction while sliding)
                 share                    fraction of the contact's dissipation given to this rock
                 energy_J                 share * (e_normal_J + e_tangential_J)
                 energy_J_per_kg          energy_J / mass of the receiving rock
                 v_impact_m_s             normal approach speed at contact start
                 delta_max_m              peak normal overlap
                 stabilized (bool)        t_start_s >= stabilization time (events before are kept)
                 open_at_end (bool)       the contact was still going on at the last frame of the run
                                          (closed there); optional for writers, default False
    /balance/    optional (files before it lack it; same schema version): the energy books, totals not
                 events (pygrind.energy.extract.balance, `read_balance`): terms (blocks, kinds, terms) J,
                 mech (blocks, 4) J at each block's last frame, block_index, last_step, initial_mech;
                 attrs kinds, terms, mech_columns (JSON), block_steps, initial_step
    attrs:       schema_version (int), engine, mode, config_toml, units (JSON), t_stabilization_s,
                 t_record_start_s, t_record_end_s, dt_s, sample_every_steps, n_frames, complete (bool),
                 truncated_frames, notes

``schema_version`` numbers this layout (1); a file without it predates the attribute and has the
same layout, so it reads as version 1.  Readers refuse other versions, and a truncated or
malformed file (a dataset, attribute or rows missing, a column of the wrong dtype), with an
:class:`~pygrind.errors.EnergyFileError` naming the file and the fault.

Allocation (§3.3): rock-rock 50/50 (two rows), ball-rock `energy.ball_share_rock` (0.9) to the rock,
rock-wall `energy.wall_share_rock` (1.0: the liner is not a breakable particle).

Writes go to ``energy.h5.part`` and are renamed to ``energy.h5`` on close, so a reader never sees a
half-written file; an interrupted run closes the partial file with ``complete = False``.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping

import h5py
import numpy as np
import pandas as pd

from ..errors import EnergyDataError, EnergyFileError
from ..fileio import regular_file
from ..validation import check, check_array, interval, shown

PARTICLE_COLUMNS: dict[str, str] = {
    "id": "int64", "type": "int32", "kind": "int8", "size_class": "int32",
    "diameter_m": "float64", "mass_kg": "float64",
}
EVENT_COLUMNS: dict[str, str] = {
    "particle_id": "int64", "partner_id": "int64", "partner_kind": "int8",
    "t_start_s": "float64", "t_end_s": "float64",
    "e_normal_J": "float64", "e_tangential_J": "float64", "share": "float64",
    "energy_J": "float64", "energy_J_per_kg": "float64",
    "v_impact_m_s": "float64", "delta_max_m": "float64", "stabilized": "bool",
}
#: event columns a writer may omit (filled with the default); written and loaded like the others
OPTIONAL_EVENT_COLUMNS: dict[str, str] = {"open_at_end": "bool"}
OPTIONAL_EVENT_DEFAULTS: dict[str, Any] = {"open_at_end": False}
ALL_EVENT_COLUMNS: dict[str, str] = {**EVENT_COLUMNS, **OPTIONAL_EVENT_COLUMNS}
UNITS: dict[str, str] = {
    "diameter_m": "m", "mass_kg": "kg", "t_start_s": "s", "t_end_s": "s", "e_normal_J": "J",
    "e_tangential_J": "J", "energy_J": "J", "energy_J_per_kg": "J/kg", "v_impact_m_s": "m/s",
    "delta_max_m": "m", "share": "-", "t_stabilization_s": "s", "dt_s": "s",
}
KIND_ROCK, KIND_BALL, KIND_WALL = 0, 1, 2
ENERGY_FILE = "energy.h5"
#: /balance (optional group, the energy books of pygrind.energy.extract.balance): contact kinds, terms
#: and the mechanical-energy columns at each block's last frame
BALANCE_KINDS = ("rock_rock", "ball_rock", "rock_wall", "ball_ball", "ball_wall")
BALANCE_TERMS = ("normal", "tangential_viscous", "tangential_friction", "rolling")
BALANCE_MECH_COLUMNS = ("kinetic_J", "rotational_J", "potential_J", "elastic_J")
SCHEMA_VERSION = 1                     # the layout above
SUPPORTED_SCHEMA_VERSIONS = (1,)


@dataclass
class BalanceBooks:
    """The energy books of a run (/balance): dissipation totals per block, kind and term, and the
    charge's mechanical energy at each block's last frame (J)."""
    block_steps: int                 # steps per block: block k holds the sample intervals ending in [k B, (k+1) B)
    block_index: np.ndarray          # (b,) block numbers k
    last_step: np.ndarray            # (b,) step of the block's last frame (-1: none seen)
    terms: np.ndarray                # (b, len(BALANCE_KINDS), len(BALANCE_TERMS)) J
    mech: np.ndarray                 # (b, len(BALANCE_MECH_COLUMNS)) J at the block's last frame
    initial_step: int                # the stream's first frame
    initial_mech: np.ndarray         # (len(BALANCE_MECH_COLUMNS),) J at the first frame
    wall_work: np.ndarray | None = None   # (b, 2) the walls' work on the particles from the contact rows:
    #                                       F . v_wall, and Ω . (x_c x F) as the meshes' torque counts it (J)


def size_class_of(diameter_m, top_size_m: float) -> np.ndarray:
    """sqrt(2) size class of each diameter counted down from the feed top size (0 = top class).

    Class c holds top / sqrt(2)^(c+1) < d <= top / sqrt(2)^c; the five feed sizes of §3.1
    (top * 2^(-0.1 k), k = 0..4) all fall in class 0."""
    d = np.asarray(diameter_m, float)
    return np.maximum(0, np.floor(np.log(top_size_m / d) / np.log(math.sqrt(2)) + 1e-9)).astype(np.int32)




class EnergyWriter:
    """Streaming writer: append event batches, then close(complete=True) to publish energy.h5.

    The event datasets stay open while writing and appends do not flush the file: HDF5 then keeps the
    last, partly filled chunk of each column in its chunk cache and compresses every chunk once, when it
    leaves the cache (full) or at close. (Reopening the datasets per append, or flushing, compressed the
    partial chunk again at every append: ~3x the compression work of a file of one chunk per column.)
    Nothing is lost by it: the file is written as energy.h5.part and only renamed at `close`."""

    def __init__(self, path: str | Path, particles: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
                 chunk: int = 65536):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.part.unlink(missing_ok=True)
        self.f = h5py.File(self.part, "w")
        g = self.f.create_group("particles")
        n = None
        for col, dt in PARTICLE_COLUMNS.items():
            a = np.asarray(particles[col]).astype(dt)
            n = len(a) if n is None else n
            if len(a) != n:
                raise ValueError(f"particles column {col} has {len(a)} rows, expected {n}")
            g.create_dataset(col, data=a)
        ev = self.f.create_group("events")
        for col, dt in ALL_EVENT_COLUMNS.items():
            ev.create_dataset(col, shape=(0,), maxshape=(None,), dtype=dt, chunks=(chunk,),
                              compression="gzip", compression_opts=1, shuffle=True)
        self._datasets = {col: ev[col] for col in ALL_EVENT_COLUMNS}
        for k, v in attrs.items():
            self.f.attrs[k] = v
        self.f.attrs["schema_version"] = SCHEMA_VERSION
        self.f.attrs["units"] = json.dumps(UNITS)
        self.f.attrs["complete"] = False
        self.n_events = 0
        self._closed = False

    def append(self, events: Mapping[str, np.ndarray]) -> None:
        """Append a batch (each column an array of equal length); batches must be time-ordered."""
        n = len(events["particle_id"])
        if n == 0:
            return
        columns = {}
        for col, dt in ALL_EVENT_COLUMNS.items():
            if col not in events and col in OPTIONAL_EVENT_DEFAULTS:
                a = np.full(n, OPTIONAL_EVENT_DEFAULTS[col], dtype=dt)
            else:
                a = np.asarray(events[col]).astype(dt, copy=False)
            if len(a) != n:
                raise ValueError(f"event column {col} has {len(a)} rows, expected {n}")
            columns[col] = a
        for col, a in columns.items():
            ds = self._datasets[col]
            ds.resize((self.n_events + n,))
            ds[self.n_events:] = a
        self.n_events += n

    def merge_late(self, late: Mapping[str, np.ndarray]) -> int:
        """Merge events older than some already appended into the table (`merge_late_events`)."""
        n = merge_late_events(self.f, late)
        self.n_events += n
        return n

    def write_balance(self, books: BalanceBooks) -> None:
        """Write the energy books as the /balance group (replacing one written before)."""
        if "balance" in self.f:
            del self.f["balance"]
        g = self.f.create_group("balance")
        g.attrs.update(kinds=json.dumps(BALANCE_KINDS), terms=json.dumps(BALANCE_TERMS),
                       mech_columns=json.dumps(BALANCE_MECH_COLUMNS), block_steps=int(books.block_steps),
                       initial_step=int(books.initial_step))
        for name, dt in (("block_index", "int64"), ("last_step", "int64"), ("terms", "float64"),
                         ("mech", "float64"), ("initial_mech", "float64")):
            g.create_dataset(name, data=np.asarray(getattr(books, name)).astype(dt))
        if books.wall_work is not None:
            g.create_dataset("wall_work", data=np.asarray(books.wall_work, float))

    def set_attrs(self, **attrs) -> None:
        for k, v in attrs.items():
            self.f.attrs[k] = v

    def close(self, complete: bool = True, **attrs) -> Path:
        """Write final attributes, close, and atomically rename .part -> energy.h5."""
        if self._closed:
            return self.path
        self.set_attrs(complete=bool(complete), n_events=self.n_events, **attrs)
        self._datasets = {}
        self.f.close()
        os.replace(self.part, self.path)
        self._closed = True
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(complete=exc_type is None)
        return False


@dataclass
class EnergyData:
    """What `load_energy` returns: particles and events as DataFrames, attrs as a dict."""
    particles: pd.DataFrame
    events: pd.DataFrame
    attrs: dict[str, Any]
    path: Path

    def attr(self, name: str) -> Any:
        """attrs[name], or an EnergyFileError naming the file if the attribute is missing."""
        if name not in self.attrs:
            raise EnergyFileError(f"{self.path}: attribute {name!r} is missing")
        return self.attrs[name]

    @property
    def record_duration_s(self) -> float:
        return float(self.attr("t_record_end_s")) - float(self.attr("t_record_start_s"))

    def recorded(self) -> pd.DataFrame:
        """Events after stabilization only (the ones that count, §3.3); the table itself (no copy)
        if every event is (as :func:`load_energy` with recorded_only gives it)."""
        st = self.events["stabilized"].to_numpy()
        return self.events if st.all() else self.events[st]

    def rocks(self) -> pd.DataFrame:
        return self.particles[self.particles["kind"] == KIND_ROCK]


def sort_events(events: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Stable sort of an event batch by start time."""
    order = np.argsort(events["t_start_s"], kind="stable")
    return {k: np.asarray(v)[order] for k, v in events.items()}


def write_energy(path: str | Path, particles: Mapping[str, np.ndarray], events: Mapping[str, np.ndarray],
                 attrs: Mapping[str, Any]) -> Path:
    """One-shot write (small runs, tests)."""
    with EnergyWriter(path, particles, attrs) as w:
        w.append(sort_events(dict(events)))
    return Path(path)


def merge_late_events(f: h5py.File, late: Mapping[str, np.ndarray], chunk: int = 65536) -> int:
    """Merge `late` events (columns of ALL_EVENT_COLUMNS, any order) into the time-ordered event
    table of an open (writable) energy file, in place: the table grows by len(late) and is rewritten
    from the back, `chunk` rows at a time, only as far forward as the earliest late event (memory: one
    chunk of every column plus the late events, whatever the table's length). Returns len(late)."""
    L = len(late["t_start_s"])
    if L == 0:
        return 0
    ev = f["events"]
    n = len(ev["t_start_s"])
    order = np.argsort(np.asarray(late["t_start_s"]), kind="stable")
    lt = {c: np.asarray(late[c])[order].astype(dt) if c in late else
          np.full(L, OPTIONAL_EVENT_DEFAULTS[c], dtype=dt) for c, dt in ALL_EVENT_COLUMNS.items()}
    for c in ALL_EVENT_COLUMNS:
        ev[c].resize((n + L,))
    b, j = n, L - 1          # main rows [0, b) and late rows [0, j] still to place
    while j >= 0 and b > 0:
        a = max(0, b - chunk)
        m = {c: ev[c][a:b] for c in ALL_EVENT_COLUMNS}
        # late events at or after this block's first start go into it (all that are left at a = 0)
        jl = 0 if a == 0 else int(np.searchsorted(lt["t_start_s"][:j + 1], m["t_start_s"][0], side="right"))
        tt = np.concatenate([m["t_start_s"], lt["t_start_s"][jl:j + 1]])
        o = np.argsort(tt, kind="stable")        # the table's rows first among equal times
        for c in ALL_EVENT_COLUMNS:
            ev[c][a + jl:b + j + 1] = np.concatenate([m[c], lt[c][jl:j + 1]])[o]
        b, j = a, jl - 1
    if j >= 0:               # an empty table: the late events are all there is
        for c in ALL_EVENT_COLUMNS:
            ev[c][:j + 1] = lt[c][:j + 1]
    f.attrs["late_events_merged"] = L
    return L


def energy_path(run_dir_or_file: str | Path) -> Path:
    p = Path(run_dir_or_file)
    return p / ENERGY_FILE if p.is_dir() else p


def _schema_version(f: h5py.File, p: Path) -> int:
    """The file's schema_version (1 if absent: the layout before the attribute); EnergyFileError
    if it is one this code does not read."""
    v = f.attrs.get("schema_version", 1)
    v = v.item() if isinstance(v, np.generic) else v
    if isinstance(v, bool) or not isinstance(v, int) or v not in SUPPORTED_SCHEMA_VERSIONS:
        raise EnergyFileError(f"{p}: energy.h5 schema_version {v!r} is not supported; this pygrind reads "
                              f"version(s) {', '.join(map(str, SUPPORTED_SCHEMA_VERSIONS))}")
    return v


@contextlib.contextmanager
def open_energy_file(path: str | Path) -> Iterator[h5py.File]:
    """energy.h5 opened read-only after its schema version is checked; EnergyDataError if it does
    not exist, EnergyFileError if it cannot be read (truncated, not HDF5) or has another schema."""
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise EnergyDataError(f"{p} does not exist: no collision-energy data in this run folder "
                              f"(run `pygrind run` with energy.mode = 'default' or 'reference')")
    regular_file(p, "energy file", error=EnergyFileError)
    try:
        f = h5py.File(p, "r")
    except OSError as e:
        raise EnergyFileError(f"{p}: cannot be read as HDF5 (truncated or not an energy file: "
                              f"{str(e).splitlines()[0] if str(e) else type(e).__name__})") from None
    with f:
        _schema_version(f, p)
        try:
            yield f
        except (OSError, KeyError, RuntimeError) as e:
            if isinstance(e, EnergyDataError):
                raise
            raise EnergyFileError(f"{p}: unreadable ({str(e).splitlines()[0] if str(e) else type(e).__name__})") \
                from None


def _read_table(f: h5py.File, p: Path, group: str, columns: Mapping[str, str],
                optional: Mapping[str, Any] | None = None, rows: int | None = None) -> pd.DataFrame:
    """The 1-D datasets of /group as a DataFrame; EnergyFileError naming the file and the column if
    one is missing (and not optional), not 1-D, of a dtype that does not cast to its declared one,
    or of another length than the first."""
    if group not in f or not isinstance(f[group], h5py.Group):
        raise EnergyFileError(f"{p}: group /{group} is missing")
    g, out, n = f[group], {}, None
    for col, want in columns.items():
        if col not in g:
            if optional and col in optional:
                continue
            raise EnergyFileError(f"{p}: dataset /{group}/{col} is missing")
        ds = g[col]
        if not isinstance(ds, h5py.Dataset) or ds.ndim != 1:
            raise EnergyFileError(f"{p}: /{group}/{col} is not a 1-D dataset")
        if not np.can_cast(ds.dtype, np.dtype(want), casting="same_kind"):
            raise EnergyFileError(f"{p}: /{group}/{col} has dtype {ds.dtype}; expected {want}")
        n = len(ds) if n is None else n
        if len(ds) != n:
            raise EnergyFileError(f"{p}: /{group}/{col} has {len(ds)} rows, /{group}/{next(iter(out))} {n}")
        out[col] = (ds[...] if rows is None else ds[:rows]).astype(want, copy=False)
    for col, default in (optional or {}).items():
        if col not in out and col in columns:
            out[col] = np.full((n or 0) if rows is None else 0, default, dtype=columns[col])
    return pd.DataFrame(out)


def read_energy_header(run_dir_or_file: str | Path) -> dict[str, Any]:
    """The attributes of energy.h5 plus n_events and n_particles, without loading the tables
    (schema-checked like :func:`load_energy`)."""
    p = energy_path(run_dir_or_file)
    with open_energy_file(p) as f:
        attrs = _attrs(f)
        check_attrs(p, attrs)
        for name, group, col in (("n_events", "events", "particle_id"), ("n_particles", "particles", "id")):
            if group not in f or col not in f[group]:
                raise EnergyFileError(f"{p}: dataset /{group}/{col} is missing")
            attrs[name] = int(f[group][col].shape[0])
    return attrs


def _attrs(f: h5py.File) -> dict[str, Any]:
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}


#: numeric attributes a reader uses, and the interval each must lie in (when present)
ATTR_BOUNDS = {"t_stabilization_s": "[0, inf) s", "t_record_start_s": "[0, inf) s", "t_record_end_s": "[0, inf) s",
               "dt_s": "(0, inf) s", "wall_share_rock": "[0, 1]", "ball_share_rock": "[0, 1]"}
#: event columns that hold dissipated energies: finite; energy_J_per_kg never below
#: -NEGATIVE_TOLERANCE times its largest magnitude (a contact's dashpot work can round below 0)
ENERGY_COLUMNS = ("e_normal_J", "e_tangential_J", "energy_J", "energy_J_per_kg")
NEGATIVE_TOLERANCE = 1e-3


def check_attrs(p: Path, attrs: dict[str, Any]) -> None:
    """EnergyFileError naming the file and the attribute if a numeric attribute the readers use is
    not a finite number in its range, the recording window is reversed, or `complete` is not a
    boolean."""
    for k, text in ATTR_BOUNDS.items():
        if k in attrs:
            check(f"{p}: attribute {k}", attrs[k], interval(text), EnergyFileError)
    t0, t1 = attrs.get("t_record_start_s"), attrs.get("t_record_end_s")
    if t0 is not None and t1 is not None and t1 < t0:
        raise EnergyFileError(f"{p}: the recording window is reversed (t_record_start_s = {t0:g} s > "
                              f"t_record_end_s = {t1:g} s)")
    if "complete" in attrs and not isinstance(attrs["complete"], (bool, np.bool_)):
        raise EnergyFileError(f"{p}: attribute complete = {shown(attrs['complete'])} is not a boolean")


def check_values(p: Path, parts: pd.DataFrame, events: pd.DataFrame) -> None:
    """EnergyFileError naming the file and the column if a particle's diameter or mass is not a
    finite positive number, an event's energy is not finite, the energies per kg are negative
    (NEGATIVE_TOLERANCE), its times are not finite,
    its share is outside [0, 1], or it names a particle the particle table does not hold."""
    for col in ("diameter_m", "mass_kg"):
        if col in parts:
            check_array(f"{p}: /particles/{col}", parts[col].to_numpy(), interval("(0, inf)"), EnergyFileError)
    for col, text in (*((c, "(-inf, inf)") for c in (*ENERGY_COLUMNS, "t_start_s", "t_end_s")), ("share", "[0, 1]")):
        if col in events:
            check_array(f"{p}: /events/{col}", events[col].to_numpy(), interval(text), EnergyFileError)
    E = events["energy_J_per_kg"].to_numpy() if "energy_J_per_kg" in events else np.zeros(0)
    if E.size and E.min() < -NEGATIVE_TOLERANCE * np.abs(E).max():
        raise EnergyFileError(f"{p}: /events/energy_J_per_kg holds negative energies (down to {E.min():.3g} J/kg; "
                              f"{int((E < 0).sum())} of {E.size} events): not a record of dissipated energies")
    if "particle_id" in events and "id" in parts and len(events):
        known = np.isin(events["particle_id"].to_numpy(), parts["id"].to_numpy())
        if not known.all():
            bad = int(events["particle_id"].to_numpy()[~known][0])
            raise EnergyFileError(f"{p}: /events/particle_id names particle {bad}, which /particles/id does not "
                                  f"hold ({int((~known).sum())} such events)")


def read_balance(run_dir_or_file: str | Path) -> BalanceBooks | None:
    """The /balance group of energy.h5 (None for files written without it, e.g. before it existed);
    EnergyFileError if it is malformed."""
    p = energy_path(run_dir_or_file)
    with open_energy_file(p) as f:
        if "balance" not in f:
            return None
        g = f["balance"]
        try:
            kinds, terms = json.loads(g.attrs["kinds"]), json.loads(g.attrs["terms"])
            data = {k: g[k][...] for k in ("block_index", "last_step", "terms", "mech", "initial_mech")}
            block_steps, initial_step = int(g.attrs["block_steps"]), int(g.attrs["initial_step"])
            wall_work = g["wall_work"][...] if "wall_work" in g else None
        except (KeyError, ValueError) as e:
            raise EnergyFileError(f"{p}: /balance is malformed ({e})") from None
    if tuple(kinds) != BALANCE_KINDS or tuple(terms) != BALANCE_TERMS or \
            data["terms"].shape[1:] != (len(BALANCE_KINDS), len(BALANCE_TERMS)):
        raise EnergyFileError(f"{p}: /balance has kinds {kinds} and terms {terms}; expected "
                              f"{list(BALANCE_KINDS)} and {list(BALANCE_TERMS)}")
    return BalanceBooks(block_steps, data["block_index"], data["last_step"], data["terms"], data["mech"],
                        initial_step, data["initial_mech"], wall_work)

#: event columns the breakage-rate analysis reads (pygrind.breakage.histories): a rate loads
#: only these, and only the recorded events (load_energy's columns and recorded_only)
RATE_EVENT_COLUMNS = ("particle_id", "partner_kind", "t_start_s", "e_normal_J", "e_tangential_J", "share",
                      "energy_J_per_kg", "stabilized")
#: rows read at a time when events are filtered while loading
READ_CHUNK = 1 << 20


def _read_events(f: h5py.File, p: Path, columns, recorded_only: bool, attrs: dict) -> pd.DataFrame:
    """/events with only ``columns`` (None: all), and with recorded_only only the stabilised events
    starting inside [t_record_start_s, t_record_end_s), read READ_CHUNK rows at a time so memory
    holds only what is kept."""
    cols = ALL_EVENT_COLUMNS if columns is None else {c: ALL_EVENT_COLUMNS[c] for c in ALL_EVENT_COLUMNS
                                                      if c in set(columns) | ({"stabilized", "t_start_s"}
                                                                               if recorded_only else set())}
    opt = {c: v for c, v in OPTIONAL_EVENT_DEFAULTS.items() if c in cols}
    if not recorded_only:
        return _read_table(f, p, "events", cols, opt)
    _read_table(f, p, "events", cols, opt, rows=0)          # the checks of a full read, no rows
    t0, t1 = (float(attrs[k]) if k in attrs else None for k in ("t_record_start_s", "t_record_end_s"))
    if t0 is None or t1 is None:
        raise EnergyFileError(f"{p}: attribute 't_record_start_s' or 't_record_end_s' is missing")
    g = f["events"]
    n = len(g["t_start_s"])
    parts: dict[str, list] = {c: [] for c in cols}
    for a in range(0, n, READ_CHUNK):
        b = min(n, a + READ_CHUNK)
        t = g["t_start_s"][a:b]
        if not np.isfinite(t).all():
            raise EnergyFileError(f"{p}: /events/t_start_s holds values that are not finite numbers")
        keep = g["stabilized"][a:b].astype(bool) & (t >= t0) & (t < t1)
        for c, dt in cols.items():
            v = g[c][a:b] if c in g else np.full(b - a, opt[c], dtype=dt)
            parts[c].append(np.asarray(v).astype(dt, copy=False)[keep])
    out = {}
    for c in cols:              # one column at a time, its chunks freed as it is joined
        v = parts.pop(c)
        out[c] = np.concatenate(v) if v else np.zeros(0, cols[c])
        del v
    return pd.DataFrame(out, copy=False)


def load_energy(run_dir_or_file: str | Path, require_complete: bool = False, columns=None,
                recorded_only: bool = False) -> EnergyData:
    """Load energy.h5 of a run folder (or the file itself) as pandas DataFrames.

    columns: the event columns to read (None: all; e.g. RATE_EVENT_COLUMNS); recorded_only: only
    the events that count (stabilised, starting inside the recording window), read in chunks.
    Raises EnergyDataError naming the path if the file is missing (e.g. the run was made with
    `energy.mode = "off"`) or, with require_complete, if the run was interrupted; EnergyFileError
    if it is unreadable, of an unknown schema version or malformed (module docstring).
    """
    p = energy_path(run_dir_or_file)
    with open_energy_file(p) as f:
        attrs = _attrs(f)
        check_attrs(p, attrs)
        parts = _read_table(f, p, "particles", PARTICLE_COLUMNS)
        events = _read_events(f, p, columns, recorded_only, attrs)
    check_values(p, parts, events)
    if require_complete and not attrs.get("complete", False):
        raise EnergyDataError(f"{p} is from an interrupted run (complete = False)")
    return EnergyData(parts, events, attrs, p)
