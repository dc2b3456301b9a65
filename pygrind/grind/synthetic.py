"""A stand-in engine for tests and dry runs: writes, for an explicit population, an energy.h5 with
known collision statistics instead of running LIGGGHTS (same schema, same particle numbering as the
deck: balls first, then rock types in order, ids ascending).

Each rock receives a Poisson number of stabilised collisions at rate ``rate_per_s`` over the
recording window (``sim.record_time_s``), at uniform random times, with lognormal mass-specific
energies (median ``median_J_per_kg``, log-sd ``sigma_ln``), independent of size; so without
weakening every rock's breakage is a Poisson process of known intensity and the top size decays
exactly first order with S = rate * E[P_B] (the test's analytic reference).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import MillConfig, dump_toml
from ..energy.store import KIND_BALL, KIND_ROCK, write_energy


@dataclass
class SyntheticEngine:
    rate_per_s: float = 30.0
    median_J_per_kg: float = 0.5
    sigma_ln: float = 1.0
    calls: int = 0
    fail_at_call: int | None = None   # raise KeyboardInterrupt at this call (a killed grind), once

    def __call__(self, cfg: MillConfig, population: list, run_dir: Path) -> Path:
        self.calls += 1
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        if self.fail_at_call is not None and self.calls == self.fail_at_call:
            self.fail_at_call = None
            (run_dir / "energy.h5.part").write_text("interrupted")
            raise KeyboardInterrupt("synthetic engine killed")
        rng = np.random.default_rng(cfg.sim.seed)
        d = np.concatenate([np.full(n, dm) for dm, n, _ in population])
        typ = np.concatenate([np.full(n, k + 1) for k, (_, n, _) in enumerate(population)])
        ball = typ == 1
        rho = np.where(ball, cfg.balls.density_g_cm3 * 1e3, cfg.rock.density_g_cm3 * 1e3)
        ids = np.arange(1, len(d) + 1)
        parts = {"id": ids, "type": typ, "kind": np.where(ball, KIND_BALL, KIND_ROCK),
                 "size_class": np.where(ball, -1, typ - 2), "diameter_m": d, "mass_kg": rho * math.pi / 6 * d ** 3}
        t0 = cfg.sim.settle_time_s + cfg.sim.stabilization_time_s
        T = cfg.sim.record_time_s
        rocks = ids[~ball]
        cnt = rng.poisson(self.rate_per_s * T, len(rocks))
        pid = np.repeat(rocks, cnt)
        n = len(pid)
        e = self.median_J_per_kg * np.exp(self.sigma_ln * rng.standard_normal(n))
        t = t0 + T * rng.random(n)
        m = parts["mass_kg"][pid - 1]
        ev = {"particle_id": pid, "partner_id": np.full(n, -1), "partner_kind": np.full(n, 2, np.int8),
              "t_start_s": t, "t_end_s": t + 1e-4, "e_normal_J": e * m, "e_tangential_J": np.zeros(n),
              "share": np.ones(n), "energy_J": e * m, "energy_J_per_kg": e, "v_impact_m_s": np.sqrt(2 * e),
              "delta_max_m": np.full(n, 1e-5), "stabilized": np.ones(n, bool)}
        attrs = {"engine": "synthetic", "mode": "synthetic", "config_toml": dump_toml(cfg, comments=False),
                 "t_stabilization_s": t0, "t_record_start_s": t0, "t_record_end_s": t0 + T, "dt_s": 1e-5,
                 "sample_every_steps": 1, "n_frames": 0, "truncated_frames": 0, "notes": "pygrind.grind.synthetic"}
        write_energy(run_dir / "energy.h5", parts, ev, attrs)
        return run_dir

    def S_per_s(self, E0: float, Eb: float, n: int = 400_000, seed: int = 7) -> float:
        """Analytic-by-quadrature breakage intensity of an undamaged rock: rate * E[P_B] (1/s),
        with E[P_B] over the lognormal energies (Monte Carlo with many samples for the tests)."""
        rng = np.random.default_rng(seed)
        e = self.median_J_per_kg * np.exp(self.sigma_ln * rng.standard_normal(n))
        return float(self.rate_per_s * np.mean(-np.expm1(-np.maximum(e - E0, 0) / Eb)))
