"""Collision-energy statistics of one run (energy.h5): spectrum (Fig. 3.7), per-particle mean energy
(Fig. 3.17), a summary per partner kind (pure functions on `EnergyData`), and the energy balance of
the run (drum work against all dissipation and the change of the charge's energy; `balance_report`,
shared by both engines, `run_energy_balance` for a LIGGGHTS run folder, and `record_run_energy`,
which adds both to a finished run's summary.json)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..engine.readers import read_torque
from ..errors import UserError
from ..runfolder import ENERGY_FILE, RunSummary
from .store import (BALANCE_KINDS, BALANCE_TERMS, KIND_BALL, KIND_ROCK, KIND_WALL, BalanceBooks, EnergyData,
                    EnergyDataError, read_balance, read_energy_header)

KIND_NAMES = {KIND_ROCK: "rock", KIND_BALL: "ball", KIND_WALL: "wall"}


@dataclass
class Spectrum:
    """Collision frequency per particle per second in log-spaced bins of mass-specific energy."""
    edges_J_per_kg: np.ndarray
    counts: np.ndarray            # events per bin
    frequency_per_particle_s: np.ndarray
    n_particles: int
    duration_s: float

    @property
    def centers_J_per_kg(self) -> np.ndarray:
        return np.sqrt(self.edges_J_per_kg[1:] * self.edges_J_per_kg[:-1])


def recorded_window(data: EnergyData) -> tuple[float, float]:
    """[t_record_start_s, t_record_end_s) of the run (s)."""
    a = data.attrs
    return float(a["t_record_start_s"]), float(a["t_record_end_s"])


def recorded_events(data: EnergyData) -> pd.DataFrame:
    """Events that start inside the recording window (after stabilization, §3.3)."""
    t0, t1 = recorded_window(data)
    ev = data.events
    t = ev["t_start_s"].to_numpy()
    return ev[ev["stabilized"].to_numpy() & (t >= t0) & (t < t1)]


def log_edges(lo: float, hi: float, per_decade: int = 10) -> np.ndarray:
    """Log-spaced bin edges covering [lo, hi] on whole decades (J/kg)."""
    if not (lo > 0 and hi >= lo):
        raise ValueError(f"energy range [{lo}, {hi}] J/kg; allowed 0 < lo <= hi")
    a, b = np.floor(np.log10(lo)), np.ceil(np.log10(hi))
    b = max(b, a + 1)
    return 10.0 ** np.linspace(a, b, int(round((b - a) * per_decade)) + 1)


def energy_spectrum(data: EnergyData, size_class: int = 0, edges: np.ndarray | None = None,
                    per_decade: int = 10, min_J_per_kg: float = 1e-6) -> Spectrum:
    """Fig. 3.7: collisions per particle per second of one size class (0 = top size) against the
    mass-specific collision energy (J/kg), recorded window only."""
    rocks = data.rocks()
    ids = rocks["id"].to_numpy()[rocks["size_class"].to_numpy() == size_class]
    if len(ids) == 0:
        raise ValueError(f"size_class = {size_class}: no rocks of that class; allowed "
                         f"{sorted(set(rocks['size_class']))}")
    ev = recorded_events(data)
    e = ev["energy_J_per_kg"].to_numpy()[np.isin(ev["particle_id"].to_numpy(), ids)]
    e = e[e >= min_J_per_kg]
    if edges is None:
        edges = log_edges(max(e.min(), min_J_per_kg) if len(e) else min_J_per_kg,
                          e.max() if len(e) else 10 * min_J_per_kg, per_decade)
    counts = np.histogram(e, bins=edges)[0]
    t0, t1 = recorded_window(data)
    dur = max(t1 - t0, 1e-300)
    return Spectrum(np.asarray(edges), counts, counts / (len(ids) * dur), len(ids), dur)


def particle_mean_energy(data: EnergyData) -> pd.DataFrame:
    """Per rock: recorded collisions, their mean and total mass-specific energy (J/kg), Fig. 3.17."""
    ev = recorded_events(data)
    g = ev.groupby("particle_id")["energy_J_per_kg"]
    out = pd.DataFrame({"n_events": g.size(), "mean_J_per_kg": g.mean(), "total_J_per_kg": g.sum()})
    rocks = data.rocks().set_index("id")
    out = rocks[["size_class", "diameter_m", "mass_kg"]].join(out, how="left")
    out["n_events"] = out["n_events"].fillna(0).astype(int)
    out["total_J_per_kg"] = out["total_J_per_kg"].fillna(0.0)
    return out


def summary(data: EnergyData, percentiles=(10, 50, 90, 99)) -> dict:
    """Events, rate per rock per second and energy percentiles (J/kg) per partner kind."""
    ev = recorded_events(data)
    t0, t1 = recorded_window(data)
    dur = t1 - t0
    n_rocks = len(data.rocks())
    out = {"file": str(data.path), "complete": bool(data.attrs.get("complete", False)),
           "mode": data.attrs.get("mode"), "sample_every_steps": data.attrs.get("sample_every_steps"),
           "record_window_s": [t0, t1], "n_events_total": int(len(data.events)),
           "n_events_recorded": int(len(ev)), "n_rocks": n_rocks,
           "events_per_rock_per_s": float(len(ev) / (n_rocks * dur)) if n_rocks and dur > 0 else float("nan"),
           "truncated_frames": int(data.attrs.get("truncated_frames", 0)),
           "open_at_end": int(data.events["open_at_end"].sum()) if "open_at_end" in data.events else 0,
           "by_partner": {}}
    for k, name in KIND_NAMES.items():
        e = ev["energy_J_per_kg"].to_numpy()[ev["partner_kind"].to_numpy() == k]
        d = {"n_events": int(len(e)),
             "events_per_rock_per_s": float(len(e) / (n_rocks * dur)) if n_rocks and dur > 0 else float("nan"),
             "total_J": float(ev["energy_J"].to_numpy()[ev["partner_kind"].to_numpy() == k].sum())}
        if len(e):
            d.update({f"p{p}_J_per_kg": float(v) for p, v in zip(percentiles, np.percentile(e, percentiles))})
        out["by_partner"][name] = d
    return out


#: the threshold of the effective energy rate the thesis quotes (§3.4.6, Fig. 3.50), J/kg
EFFECTIVE_THRESHOLD_J_PER_KG = 0.3


def effective_energy_rate(data: EnergyData, size_class: int = 0,
                          threshold_J_per_kg: float = EFFECTIVE_THRESHOLD_J_PER_KG) -> dict[str, float]:
    """Σ(E - threshold)⁺ over the recorded collisions of one size class's rocks, per rock and per
    second of the recording window (J/kg/s): the effective energy rate the thesis quotes per speed and
    lifter size (§3.4.6, Fig. 3.50). E on the total basis (normal damping + tangential work, §3.3) and
    on the normal basis (the normal damping work alone: E x e_normal / (e_normal + e_tangential));
    keys 'total', 'normal' and 'total_<kind>', 'normal_<kind>' per partner kind (rock, ball, wall)."""
    ev = recorded_events(data)
    t0, t1 = recorded_window(data)
    rocks = data.rocks()
    ids = rocks["id"].to_numpy()[rocks["size_class"].to_numpy() == size_class]
    if not len(ids) or t1 <= t0:
        raise UserError(f"{data.path}: no rock of size class {size_class}, or an empty recording window")
    ev = ev[np.isin(ev["particle_id"].to_numpy(), ids)]
    e = ev["energy_J_per_kg"].to_numpy(float)
    en, et = ev["e_normal_J"].to_numpy(float), ev["e_tangential_J"].to_numpy(float)
    frac_n = np.divide(en, en + et, out=np.zeros_like(en), where=(en + et) > 0)
    kind = ev["partner_kind"].to_numpy()
    per = len(ids) * (t1 - t0)
    out = {}
    for basis, eb in (("total", e), ("normal", e * frac_n)):
        eff = np.maximum(eb - threshold_J_per_kg, 0.0)
        out[basis] = float(eff.sum() / per)
        out.update({f"{basis}_{name}": float(eff[kind == k].sum() / per) for k, name in KIND_NAMES.items()})
    return out


# ---- the energy books: drum work = Σ dissipation + Δ(kinetic + potential + elastic energy)

#: documented closure tolerance |Σ terms / drum work - 1| per engine (docs/energy.md, "Energy balance")
BALANCE_TOLERANCE = {"liggghts": 0.03, "refdem": 0.01}
#: the sinks of the identity (dissipation) and the changes of stored energy, in report order
DISSIPATION_TERMS = BALANCE_TERMS
STORED_TERMS = ("delta_kinetic", "delta_potential", "delta_elastic")


def balance_report(terms_J: dict, drum_work_J: float, window_s, tolerance: float,
                   by_kind_J: dict | None = None) -> dict:
    """The `energy_balance` entry of summary.json (both engines): each term (J) and its share of the
    drum work, closure = Σ terms / drum work, and a warning when |closure - 1| > tolerance."""
    total = float(sum(terms_J.values()))
    w = float(drum_work_J)
    closure = total / w if w != 0 else float("nan")
    out = {"window_s": [float(window_s[0]), float(window_s[1])], "drum_work_J": w,
           "terms_J": {k: float(v) for k, v in terms_J.items()},
           "shares_of_drum_work": {k: (float(v) / w if w != 0 else float("nan")) for k, v in terms_J.items()},
           "sum_of_terms_J": total, "closure": closure, "tolerance": float(tolerance), "warning": None}
    if by_kind_J is not None:
        out["by_kind_J"] = by_kind_J
    if not np.isfinite(closure) or abs(closure - 1.0) > tolerance:
        out["warning"] = (f"energy books do not close: Σ terms / drum work = {closure:.4g} over "
                          f"{window_s[0]:.4g}-{window_s[1]:.4g} s (tolerance {tolerance:.0%})")
    return out


def drum_work_from_torque(torque_Nm: pd.Series, interval_steps: int, omega_rad_s: float, dt_s: float,
                          step_from: int, step_to: int) -> float:
    """Work of the drum on the charge over steps (step_from, step_to] (J): torque x omega x time,
    from the interval means of post/torque.txt (index = last step of an interval of `interval_steps`
    steps; intervals cut by the window count in proportion)."""
    ends = torque_Nm.index.to_numpy(np.int64)
    starts = ends - int(interval_steps)
    overlap = np.clip(np.minimum(ends, step_to) - np.maximum(starts, step_from), 0, None)
    return float((torque_Nm.to_numpy(float) * overlap).sum() * dt_s * omega_rad_s)


def books_window(books: BalanceBooks, step_lo: int, step_hi: int) -> tuple[np.ndarray, int, np.ndarray, int, np.ndarray]:
    """The window of the books inside steps [step_lo, step_hi]: (mask of its blocks, the step and the
    mechanical energies of its start frame (the first block end or the stream's first frame at or after
    step_lo), and of its end frame (the last block end at or before step_hi)). ValueError if empty."""
    ref_step = np.concatenate([[books.initial_step], books.last_step])
    ref_mech = np.vstack([books.initial_mech[None, :], books.mech])
    seen = ref_step >= 0
    start = np.nonzero(seen & (ref_step >= step_lo))[0]
    end = np.nonzero(seen & (ref_step <= step_hi))[0]
    if not len(start) or not len(end) or end[-1] <= start[0]:
        raise ValueError(f"energy books: no block ends between steps {step_lo} and {step_hi}")
    a, b = int(start[0]), int(end[-1])
    sel = np.zeros(len(books.block_index), bool)
    sel[a:b] = True                      # blocks after the start frame's block up to the end frame's
    return sel, int(ref_step[a]), ref_mech[a], int(ref_step[b]), ref_mech[b]


def liggghts_balance(books: BalanceBooks, torque_Nm: pd.Series, interval_steps: int, omega_rad_s: float,
                     dt_s: float, t_from_s: float, tolerance: float = BALANCE_TOLERANCE["liggghts"]) -> dict:
    """The energy balance of a LIGGGHTS run from the books of energy.h5 and post/torque.txt: from the
    first block end at or after t_from_s (the recording window) to the last block end that the torque
    file covers (its intervals start after the rotation does and end at the last full interval)."""
    ends = torque_Nm.index.to_numpy(np.int64)
    lo = max(int(np.ceil(t_from_s / dt_s - 1e-6)), int(ends.min()) - int(interval_steps))
    sel, step_a, mech_a, step_b, mech_b = books_window(books, lo, int(ends.max()))
    per_kind = books.terms[sel].sum(axis=0)               # (kinds, terms)
    terms = {t: float(per_kind[:, k].sum()) for k, t in enumerate(BALANCE_TERMS)}
    d = mech_b - mech_a
    terms.update(delta_kinetic=float(d[0] + d[1]), delta_potential=float(d[2]),
                 delta_elastic=float(d[3]) if np.isfinite(d[3]) else 0.0)
    by_kind = {kind: {t: float(per_kind[i, k]) for k, t in enumerate(BALANCE_TERMS)}
               for i, kind in enumerate(BALANCE_KINDS)}
    work = drum_work_from_torque(torque_Nm, interval_steps, omega_rad_s, dt_s, step_a, step_b)
    out = balance_report(terms, work, (step_a * dt_s, step_b * dt_s), tolerance, by_kind)
    if books.wall_work is not None:      # the check: the walls' work summed from the contact rows
        w_rows = float(books.wall_work[sel, 0].sum())
        out["drum_work_from_contacts_J"] = w_rows
        out["drum_work_from_contacts_torque_J"] = float(books.wall_work[sel, 1].sum())
        out["closure_from_contacts"] = out["sum_of_terms_J"] / w_rows if w_rows else float("nan")
    return out


def run_energy_balance(run_dir, omega_rad_s: float, dt_s: float, t_from_s: float) -> dict | None:
    """The energy balance of a LIGGGHTS run folder (energy.h5 /balance + post/torque.txt); None if the
    run has no books (energy.h5 written before them) or no torque file."""
    run_dir = Path(run_dir)
    books = read_balance(run_dir)
    tq = run_dir / "post" / "torque.txt"
    if books is None or not tq.exists():
        return None
    torque = read_torque(tq).sort_index()
    if len(torque) < 2:
        return None
    interval = int(np.median(np.diff(torque.index.to_numpy(np.int64))))
    return liggghts_balance(books, torque, interval, omega_rad_s, dt_s, t_from_s)


def record_run_energy(run_dir) -> RunSummary:
    """Add the collision energies to a finished LIGGGHTS run's record: summary.json's "energy"
    (energy.h5's events, completeness, mode; None without energy.h5) and "energy_balance" (the books
    over the recording window, `run_energy_balance`; an {"error"} entry if they cannot be read, never
    fatal to the record). Rewrites summary.json; returns the summary."""
    run_dir = Path(run_dir)
    s = RunSummary.read(run_dir)
    eh5 = run_dir / ENERGY_FILE
    s.energy, s.energy_balance = None, None
    if eh5.exists():
        try:
            h = read_energy_header(eh5)
            s.energy = {"events": h["n_events"], "complete": bool(h.get("complete", False)),
                        "mode": str(h.get("mode", ""))}
        except EnergyDataError as e:      # a damaged file is reported, never fatal to the summary
            s.energy = {"events": 0, "complete": False, "mode": "", "error": str(e)}
        else:
            try:
                s.energy_balance = run_energy_balance(run_dir, s.omega_rad_s, s.dt_s,
                                                      float(s.durations_s["energies_counted_from"]))
            except (EnergyDataError, ValueError, KeyError) as e:
                s.energy_balance = {"error": str(e)}
    s.write(run_dir)
    return s
