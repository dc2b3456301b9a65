"""Stochastic replay of the recorded collision histories (Lee 2022, §3.3, Fig. 3.12) and the
weakening measure of §3.4.2.

Each effective collision of an unbroken rock breaks it when a seeded uniform random number is
below P_B (Eq. 3.5); unbroken rocks are weakened after each effective collision (Eqs. 3.9-3.12) if
gamma_D is set; broken rocks get t10 from Eq. (3.13) and progeny fractions (§3.3.2).  Histories
are repeated cyclically in time beyond the DEM window (as in :mod:`pygrind.breakage.cyclic`), so the
replay's expectation is exactly ``rate.survival_collision`` and the two converge as rocks are added.
The same seed gives the same result.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ValidationError
from ..figures import render
from ..fileio import atomic_write_json
from ..validation import check, check_type, integer
from .cyclic import survival_collision, time_grid_s, walk_collisions
from .histories import Histories, load_histories
from .params import Material
from .progeny import progeny_mass_fractions

#: most points of a run replay's time grid (each costs a pass over every rock's history)
MAX_REPLAY_TIMES = 100_000


@dataclass
class ReplayResult:
    seed: int
    t_s: np.ndarray
    w_simulated: np.ndarray        # mass fraction of the rocks not yet broken at t
    w_expected: np.ndarray         # expectation (rate.survival_collision)
    break_time_s: np.ndarray       # per rock, inf if unbroken at t_s[-1]
    break_t10: np.ndarray          # per rock, nan if unbroken
    progeny: dict | None           # mass-weighted mean progeny fractions of the broken rocks


def replay(h: Histories, mat: Material, t_s, seed: int, size_basis: str = "particle",
           progeny_family: str = "rosin_rammler") -> ReplayResult:
    """Seeded replay of h (usually one size class) over the grid t_s (s)."""
    rng = np.random.default_rng(seed)
    wk = walk_collisions(h, mat, t_s, rng, size_basis)
    w = h.mass_kg / h.mass_kg.sum()
    sim = (wk.break_time_s[None, :] > wk.t_s[:, None]).astype(float) @ w
    exp_ = np.exp(wk.log_survival).T @ w
    prog = None
    broken = np.flatnonzero(np.isfinite(wk.break_time_s))
    cls = int(h.size_class.min())
    top = h.top_size_mm
    if len(broken) and cls >= 0:
        try:
            acc = None
            for i in broken:
                pf = progeny_mass_fractions(wk.break_t10[i], int(h.size_class[i]), top,
                                            parent_mm=float(h.diameter_mm[i]), family=progeny_family)
                acc = pf.fractions * h.mass_kg[i] if acc is None else acc + pf.fractions * h.mass_kg[i]
            m = h.mass_kg[broken].sum()
            prog = {"classes": pf.classes.tolist(), "sieves_mm": pf.sieves_mm.tolist(),
                    "fractions": (acc / m).tolist(), "mean_t10": float(np.mean(wk.break_t10[broken]))}
        except ValueError:
            prog = None
    return ReplayResult(seed, wk.t_s, sim, exp_, wk.break_time_s, wk.break_t10, prog)


def weakening_measure(t_s, w_with, w_without, w_floor: float = 0.1):
    """§3.4.2: area enclosed by the curve w(t), t = 0 and w = w_floor, with vs without weakening.

    Returns (area_with, area_without, ratio), areas in min (w is dimensionless).  The curves must
    reach w_floor inside the grid (the area is integral of max(w - w_floor, 0) dt)."""
    t = np.asarray(t_s, float) / 60.0
    a = []
    for w in (w_with, w_without):
        w = np.asarray(w, float)
        if w.min() > w_floor:
            raise ValueError(f"curve does not reach w = {w_floor} within t <= {t[-1]:.3g} min; extend the grid")
        a.append(float(np.trapezoid(np.maximum(w - w_floor, 0.0), t)))
    return a[0], a[1], a[0] / a[1]


@dataclass
class RunReplay:
    """The replay of one size class of a run (``pygrind replay``, :func:`replay_run`): the seeded
    simulation against its expectation over a time grid reaching w = 0.02 without weakening, and
    the weakening measure of §3.4.2 when the material weakens."""
    run_dir: Path
    size_class: int
    material: Material
    n_rocks: int
    result: ReplayResult
    w_no_weakening: np.ndarray | None
    weakening: dict | None

    @property
    def n_broken(self) -> int:
        return int(np.isfinite(self.result.break_time_s).sum())

    def to_dict(self) -> dict:
        r = self.result
        return {"run_dir": str(self.run_dir), "seed": r.seed, "size_class": self.size_class,
                "material": self.material.to_dict(), "n_rocks": self.n_rocks, "n_broken": self.n_broken,
                "max_abs_diff_simulated_expected": float(np.max(np.abs(r.w_simulated - r.w_expected))),
                "weakening_measure": self.weakening, "progeny": r.progeny, "t_min": (r.t_s / 60).tolist(),
                "w_simulated": r.w_simulated.tolist(), "w_expected": r.w_expected.tolist()}

    def report(self) -> str:
        d = self.to_dict()
        lines = [f"replay seed {d['seed']}: {d['n_broken']}/{d['n_rocks']} rocks of class {self.size_class} broken "
                 f"by {self.result.t_s[-1] / 60:.3g} min; max |simulated - expected| = "
                 f"{d['max_abs_diff_simulated_expected']:.3g}"]
        if self.weakening and "ratio" in self.weakening:
            lines.append(f"weakening measure (area to w = 0.1, with / without): {self.weakening['ratio']:.3f}")
        return "\n".join(lines)

    def plot(self, target=None):
        """replay_seed<N>.png: the simulated and expected fraction remaining against time."""
        r = self.result

        def draw(ax):
            ax.plot(r.t_s / 60, r.w_simulated, label=f"simulated (seed {r.seed})")
            ax.plot(r.t_s / 60, r.w_expected, "--", label="expected")
            if self.w_no_weakening is not None:
                ax.plot(r.t_s / 60, self.w_no_weakening, ":", label="expected, no weakening")
            ax.set_xlabel("grinding time (min)")
            ax.set_ylabel("weight fraction remaining in the class")
            ax.legend()
        return render(target, [(f"replay_seed{r.seed}.png", (5.5, 4), 1, draw)])

    def save(self, folder) -> list[Path]:
        """replay_seed<N>.json and its figure into folder."""
        png = self.plot(folder)[0]
        js = atomic_write_json(Path(folder) / f"replay_seed{self.result.seed}.json", {**self.to_dict(), "figure": png})
        return [js, Path(png)]


def replay_run(run_dir, material: Material, seed: int, size_class: int = 0, n_times: int = 201,
               energy_basis: str = "total", wall_share: float | None = None,
               size_basis: str = "particle") -> RunReplay:
    """Replay one size class of a run folder's recorded histories with `seed` (:func:`replay`), on
    n_times points of a grid that reaches w = 0.02 without weakening; with weakening also the
    expectation without it and the weakening measure."""
    check("n_times", n_times, integer(2, MAX_REPLAY_TIMES), ValidationError)
    check("seed", seed, integer(0, 2 ** 63, hi_open=True), ValidationError)
    check("size_class", size_class, integer(0, 1 << 16), ValidationError)
    material = Material() if material is None else check_type("material", material, Material, "a pygrind.Material")
    h = load_histories(run_dir, energy_basis, wall_share).of_class(size_class)
    t = time_grid_s(h, material.replace(gamma_D=None), w_end=0.02, n=n_times, size_basis=size_basis)
    res = replay(h, material, t, seed, size_basis)
    w_no = survival_collision(h, material.replace(gamma_D=None), t, size_basis) if material.weakening else None
    meas = None
    if material.weakening:
        try:
            aw, an, ratio = weakening_measure(t, res.w_expected, w_no)
            meas = {"area_weakening_min": aw, "area_no_weakening_min": an, "ratio": ratio}
        except ValueError as e:
            meas = {"error": str(e)}
    return RunReplay(Path(run_dir), size_class, material, h.n_rocks, res, w_no, meas)
