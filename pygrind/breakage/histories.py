"""Per-rock collision histories from energy.h5, arranged for vectorised breakage analysis.

Only stabilised events (§3.3: energies count from 5 s on) received by rocks inside the recording
window [t_record_start_s, t_record_end_s) are kept; events are sorted by (rock, time).  Rocks with no
event are kept too (they survive with probability 1).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..energy.store import KIND_ROCK, KIND_WALL, RATE_EVENT_COLUMNS, EnergyData, load_energy
from ..errors import UserError
from ..validation import check, choice, interval


@dataclass
class Histories:
    particle_id: np.ndarray       # (n_rocks,) int64
    diameter_mm: np.ndarray       # (n_rocks,)
    mass_kg: np.ndarray           # (n_rocks,)
    size_class: np.ndarray        # (n_rocks,) 0 = top size
    top_size_mm: float            # upper sieve of class 0 (config rock.top_size_mm, else largest rock)
    T_rec_s: float                # observation window length
    ev_rock: np.ndarray           # (n_events,) index into the rock arrays, sorted by (rock, time)
    ev_tau_s: np.ndarray          # (n_events,) time since the window start
    ev_E: np.ndarray              # (n_events,) mass-specific energy received (J/kg)
    source: str = ""
    revolution_s: float | None = None   # drum revolution period of the run (s), if known

    @property
    def n_rocks(self) -> int:
        return len(self.particle_id)

    @property
    def n_events(self) -> int:
        return len(self.ev_E)

    def classes(self) -> np.ndarray:
        return np.unique(self.size_class)

    def class_size_mm(self, c) -> np.ndarray:
        """Upper sieve size of sqrt(2) class c: top / sqrt(2)^c (mm)."""
        return self.top_size_mm * 2.0 ** (-0.5 * np.asarray(c, float))

    def sizes_mm(self, basis: str = "particle") -> np.ndarray:
        """Size x used in E_0 = xE0/x and E_b(x): each rock's diameter, or its class's upper sieve."""
        if check("size_basis", basis, choice("particle", "class")) == "particle":
            return self.diameter_mm
        return self.class_size_mm(self.size_class)

    def select(self, rocks: np.ndarray) -> "Histories":
        """Sub-history of the given rock indices (e.g. one size class)."""
        rocks = np.asarray(rocks, int)
        new = -np.ones(self.n_rocks, int)
        new[rocks] = np.arange(len(rocks))
        keep = new[self.ev_rock] >= 0
        er = new[self.ev_rock[keep]]
        order = np.lexsort((self.ev_tau_s[keep], er))
        return Histories(self.particle_id[rocks], self.diameter_mm[rocks], self.mass_kg[rocks],
                         self.size_class[rocks], self.top_size_mm, self.T_rec_s, er[order],
                         self.ev_tau_s[keep][order], self.ev_E[keep][order], self.source, self.revolution_s)

    def window(self, start_s: float, end_s: float) -> "Histories":
        """The sub-record [start_s, end_s) of the window, its times counted from start_s; every rock
        is kept (a rock with no event there survives it with probability 1)."""
        if not 0.0 <= start_s < end_s <= self.T_rec_s * (1 + 1e-12):
            raise UserError(f"window [{start_s}, {end_s}) s is not inside the record [0, {self.T_rec_s}] s")
        keep = (self.ev_tau_s >= start_s) & (self.ev_tau_s < end_s)
        return Histories(self.particle_id, self.diameter_mm, self.mass_kg, self.size_class, self.top_size_mm,
                         float(end_s - start_s), self.ev_rock[keep], self.ev_tau_s[keep] - start_s,
                         self.ev_E[keep], self.source, self.revolution_s)

    def of_class(self, c: int) -> "Histories":
        idx = np.flatnonzero(self.size_class == c)
        if len(idx) == 0:
            raise UserError(f"size class {c} has no rocks in {self.source or 'the data'}; "
                            f"classes present: {self.classes().tolist()}")
        return self.select(idx)

    def offsets(self) -> np.ndarray:
        """Start of each rock's events in ev_* (length n_rocks + 1)."""
        return np.concatenate(([0], np.cumsum(np.bincount(self.ev_rock, minlength=self.n_rocks))))


def _revolution_s(attrs: dict) -> float | None:
    """Drum revolution period (s) of the run's condition (config_toml attribute), None if unknown."""
    try:
        from ..config import from_dict
        from ..quantities import mill_quantities
        return 60.0 / mill_quantities(from_dict(tomllib.loads(attrs.get("config_toml", "") or ""))).rpm
    except Exception:   # noqa: BLE001 - an older or foreign file: the bootstrap falls back to T/4
        return None


def _top_size_mm(attrs: dict, rock_d_mm: np.ndarray) -> float:
    try:
        cfg = tomllib.loads(attrs.get("config_toml", "") or "")
        return float(cfg["rock"]["top_size_mm"])
    except (tomllib.TOMLDecodeError, RecursionError, KeyError, TypeError, ValueError):
        return float(rock_d_mm.max()) if len(rock_d_mm) else float("nan")


ENERGY_BASES = ("total", "normal")


def histories_from_energy(data: EnergyData, basis: str = "total", wall_share: float | None = None) -> Histories:
    """Per-rock histories of the recorded events. basis 'total': normal damping plus tangential
    dissipation (as stored); 'normal': the normal damping work of Eq. (3.4) alone, the receiving rock's
    share of e_normal_J.  wall_share re-allocates rock-wall contacts at analysis time: the rock
    receives that fraction of the contact's dissipation instead of the share stored at extraction
    (energy.wall_share_rock, 1 by default); 0 leaves the wall contacts out."""
    check("energy basis", basis, choice(*ENERGY_BASES))
    if wall_share is not None:
        check("wall share", wall_share, interval("[0, 1]"))
    parts = data.particles
    rocks = parts[parts["kind"].to_numpy() == KIND_ROCK]
    if len(rocks) == 0:
        raise UserError(f"{data.path}: no rock particles in /particles")
    pid = rocks["id"].to_numpy(np.int64)
    d_mm = rocks["diameter_m"].to_numpy(float) * 1e3
    t0 = float(data.attr("t_record_start_s"))
    t1 = float(data.attr("t_record_end_s"))
    T = t1 - t0
    if not T > 0:
        raise UserError(f"{data.path}: recording window t_record_end_s - t_record_start_s = {T} s; "
                              f"allowed (0, inf)")
    ev = data.recorded()
    t = ev["t_start_s"].to_numpy(float)
    e = ev["energy_J_per_kg"].to_numpy(float)
    if basis == "normal":
        en, et = ev["e_normal_J"].to_numpy(float), ev["e_tangential_J"].to_numpy(float)
        tot = en + et
        e = np.where(tot > 0, e * en / np.where(tot > 0, tot, 1.0), 0.0)
    if wall_share is not None:
        wall = ev["partner_kind"].to_numpy() == KIND_WALL
        stored = ev["share"].to_numpy(float)
        e = np.where(wall, np.where(stored > 0, e * wall_share / np.where(stored > 0, stored, 1.0), 0.0), e)
    order_ids = np.argsort(pid)
    pos = np.searchsorted(pid[order_ids], ev["particle_id"].to_numpy(np.int64))
    pos = np.clip(pos, 0, len(pid) - 1)
    is_rock = pid[order_ids][pos] == ev["particle_id"].to_numpy(np.int64)
    keep = is_rock & (t >= t0) & (t < t1) & np.isfinite(e) & (e > 0)
    er = order_ids[pos[keep]]
    tau = t[keep] - t0
    order = np.lexsort((tau, er))
    return Histories(pid, d_mm, rocks["mass_kg"].to_numpy(float), rocks["size_class"].to_numpy(int),
                     _top_size_mm(data.attrs, d_mm), T, er[order], tau[order], e[keep][order],
                     str(data.path), _revolution_s(data.attrs))


def load_histories(run_dir: str | Path, basis: str = "total", wall_share: float | None = None) -> Histories:
    """Histories of a run folder (or energy.h5 path); a UserError naming the path if there is none."""
    return histories_from_energy(load_run_energy(run_dir, RATE_EVENT_COLUMNS, recorded_only=True), basis,
                                 wall_share)


def load_run_energy(run_dir: str | Path, columns=None, recorded_only: bool = False) -> EnergyData:
    """energy.h5 of a run folder (or the file itself), read once so several bases can be drawn from it;
    a UserError naming the path if there is none, if the folder holds a killed run
    (pygrind.runfolder.check_not_killed) or if it cannot be read (EnergyDataError, or its
    EnergyFileError for a truncated, foreign-schema or malformed file).  columns, recorded_only:
    what of the events to read (:func:`pygrind.energy.store.load_energy`; RATE_EVENT_COLUMNS and
    recorded_only are all the histories need)."""
    from ..runfolder import check_not_killed
    p = Path(run_dir)
    if not p.exists():
        raise UserError(f"run folder {p} does not exist (no energy.h5 to analyse)")
    check_not_killed(p)
    return load_energy(run_dir, columns=columns, recorded_only=recorded_only)
