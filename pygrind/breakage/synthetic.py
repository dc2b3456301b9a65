"""Synthetic energy.h5 data with known collision rates and energy distributions (for tests and demos).

Each rock gets a Poisson number of collisions in the recording window at rate
f(x) = rate_per_s * (x / x_top)^rate_exponent, starting at uniform random times, with lognormal
mass-specific energies of median median_J_per_kg * (x / x_top)^energy_exponent and log-sd
sigma_ln.  A few events before stabilisation (flag False) are added so readers must filter them.
The file has exactly the energy.h5 schema (written with pygrind.energy.store.write_energy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import MillConfig, dump_toml
from ..energy.store import KIND_BALL, KIND_ROCK, write_energy


@dataclass
class SyntheticSpec:
    top_size_mm: float = 6.675
    n_sizes: int = 5                  # sizes top * 2^(-0.1 k) in the single sqrt(2) feed class
    rocks_per_size: int = 40
    n_balls: int = 10
    density_kg_m3: float = 3500.0
    rate_per_s: float = 40.0          # collisions per second of a top-size rock
    rate_exponent: float = 0.0
    median_J_per_kg: float = 0.05      # with sigma_ln 1.2, rate 40/s: S ~ 3/min for xE0 = 2, E_b = 8.1
    energy_exponent: float = 0.0
    sigma_ln: float = 1.2
    t_stabilization_s: float = 5.0
    record_time_s: float = 5.0
    pre_events_per_rock: int = 3      # unstabilised events (must be ignored)
    seed: int = 1


def synthetic_data(spec: SyntheticSpec):
    """(particles, events, attrs) dicts in the energy.h5 schema."""
    rng = np.random.default_rng(spec.seed)
    sizes_mm = spec.top_size_mm * 2.0 ** (-0.1 * np.arange(spec.n_sizes))
    d_rock_mm = np.repeat(sizes_mm, spec.rocks_per_size)
    n_r = len(d_rock_mm)
    n_b = spec.n_balls
    d_m = np.concatenate([np.full(n_b, 0.0254), d_rock_mm * 1e-3])
    rho = np.concatenate([np.full(n_b, 7800.0), np.full(n_r, spec.density_kg_m3)])
    particles = {
        "id": np.arange(1, n_b + n_r + 1),
        "type": np.concatenate([np.ones(n_b, int), 2 + np.repeat(np.arange(spec.n_sizes), spec.rocks_per_size)]),
        "kind": np.concatenate([np.full(n_b, KIND_BALL), np.full(n_r, KIND_ROCK)]),
        "size_class": np.concatenate([np.full(n_b, -1), np.zeros(n_r, int)]),
        "diameter_m": d_m,
        "mass_kg": rho * math.pi / 6 * d_m ** 3,
    }
    rock_ids = particles["id"][n_b:]
    rel = d_rock_mm / spec.top_size_mm
    t0, T = spec.t_stabilization_s, spec.record_time_s
    counts = rng.poisson(spec.rate_per_s * rel ** spec.rate_exponent * T)
    pid = np.repeat(rock_ids, counts)
    med = np.repeat(spec.median_J_per_kg * rel ** spec.energy_exponent, counts)
    e = med * np.exp(spec.sigma_ln * rng.standard_normal(len(pid)))
    t = t0 + T * rng.random(len(pid))
    # unstabilised events (large energies, so including them by mistake would show)
    npre = spec.pre_events_per_rock * n_r
    pid = np.concatenate([np.repeat(rock_ids, spec.pre_events_per_rock), pid])
    e = np.concatenate([np.full(npre, 50.0 * spec.median_J_per_kg), e])
    t = np.concatenate([t0 * rng.random(npre), t])
    mass = particles["mass_kg"][pid - 1]
    n = len(pid)
    partner_kind = rng.integers(0, 3, n).astype(np.int8)
    events = {
        "particle_id": pid, "partner_id": np.where(partner_kind == 2, -1, rng.integers(1, n_b + 1, n)),
        "partner_kind": partner_kind, "t_start_s": t, "t_end_s": t + 1e-4,
        "e_normal_J": 0.8 * e * mass, "e_tangential_J": 0.2 * e * mass, "share": np.ones(n),
        "energy_J": e * mass, "energy_J_per_kg": e, "v_impact_m_s": np.sqrt(2 * e),
        "delta_max_m": np.full(n, 1e-5), "stabilized": t >= t0,
    }
    cfg = MillConfig().replace(rock={"top_size_mm": spec.top_size_mm, "n_sizes": spec.n_sizes})
    attrs = {"engine": "synthetic", "mode": "synthetic", "config_toml": dump_toml(cfg, comments=False),
             "t_stabilization_s": t0, "t_record_start_s": t0, "t_record_end_s": t0 + T, "dt_s": 1e-5,
             "sample_every_steps": 1, "n_frames": 0, "truncated_frames": 0,
             "notes": f"synthetic: {spec}"}
    return particles, events, attrs


def write_synthetic(run_dir: str | Path, spec: SyntheticSpec | None = None, **kw) -> Path:
    """Write RUN_DIR/energy.h5 from a SyntheticSpec (fields may be given as keywords)."""
    spec = spec or SyntheticSpec(**kw)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    p, e, a = synthetic_data(spec)
    return write_energy(run_dir / "energy.h5", p, e, a)
