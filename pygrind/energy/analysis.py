"""Collision-energy statistics of one run (energy.h5): spectrum (Fig. 3.7), per-particle mean energy
(Fig. 3.17) and a summary per partner kind. Pure functions on `EnergyData`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .store import KIND_BALL, KIND_ROCK, KIND_WALL, EnergyData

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
