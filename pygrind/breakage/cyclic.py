"""Expected survival of the top-size class and the specific rate of breakage S (Lee 2022, §3.4.3-3.4.4).

All functions take :class:`~pygrind.breakage.histories.Histories` (per-rock collision energies over a
DEM window of length T_rec in which nothing broke: the "basic energy data") and a
:class:`~pygrind.breakage.params.Material`.  Time is in s inside, S in 1/min at the interface.

Without weakening a rock's survival after grinding time t is, by Eqs. (3.5), (3.18)-(3.19),

    P_S,i(t) = exp(-lambda_i t),   lambda_i = sum_k (E_k - E_0,i)^+ / (E_b,i T_rec)  (= f (E - E_0)_i / E_b)

and the class's remaining mass fraction is E_S(t) = sum_i m_i P_S,i(t) / sum_i m_i (Eq. 3.17 without
damage).  S by Eq. (3.20) is -ln E_S(1 min).

With weakening the DEM window is shorter than the grinding time, so each rock's recorded history is
repeated cyclically (collision k of cycle c happens at c T_rec + tau_k).  Two ways are provided:

* ``survival_collision``: per-collision Tavares-King damage (Eqs. 3.9-3.12) along each rock's
  history.  Because the damage depends only on the energies, the damage path given survival is
  deterministic and the expected survival is the product of the per-collision survival
  probabilities exp(-(E_k - E_0,k)^+ / E_b,k): this is exactly the expectation of the seeded
  replay of §3.3 (``pygrind.breakage.replay``).
* ``survival_cumulative``: the basic-energy-data procedure of Eqs. (3.14)-(3.17): total effective
  energy up to t, one damage from it (Eq. 3.15, E_f,0 at 99 %), updated E_0', E_b', recomputed total.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lstsq
from scipy.optimize import brentq
from scipy.special import logsumexp

from .histories import Histories
from .params import Material
from .probability import fracture_energy
from .progeny import t10_from_energy
from .weakening import damage

SECONDS_PER_MIN = 60.0


# ----------------------------------------------------------------------------- no weakening
def effective_sums(h: Histories, mat: Material, size_basis: str = "particle"):
    """Per rock: sum of effective energies (J/kg), number of effective collisions, over the window."""
    x = h.sizes_mm(size_basis)
    E0 = mat.E0(x)
    eff = h.ev_E - E0[h.ev_rock]
    eff = np.where((eff > 0) & (h.ev_E >= mat.e_min_J_per_kg), eff, 0.0)
    s = np.bincount(h.ev_rock, weights=eff, minlength=h.n_rocks)
    n = np.bincount(h.ev_rock, weights=(eff > 0).astype(float), minlength=h.n_rocks)
    return s, n


def loads_per_s(h: Histories, mat: Material, size_basis: str = "particle") -> np.ndarray:
    """lambda_i = f_i (E - E_0)_i / E_b,i (1/s), the exponent rate of Eq. (3.19) per rock."""
    s, _ = effective_sums(h, mat, size_basis)
    return s / (mat.Eb(h.sizes_mm(size_basis)) * h.T_rec_s)


def survival_no_weakening(h: Histories, mat: Material, t_s, size_basis: str = "particle") -> np.ndarray:
    """E_S(t) of all rocks in h, mass-weighted (Eqs. 3.17, 3.19 without damage); t in s."""
    lam = loads_per_s(h, mat, size_basis)
    t = np.atleast_1d(np.asarray(t_s, float))
    w = h.mass_kg / h.mass_kg.sum()
    return np.exp(-np.outer(t, lam)) @ w


def S_eq320(h: Histories, mat: Material, size_basis: str = "particle") -> float:
    """Eq. (3.20): S = -ln[sum_i w_i exp(-f (E-E_0)_i / E_b * 1 min) / sum_i w_i], in 1/min."""
    lam = loads_per_s(h, mat, size_basis)
    return _denoise(float(-logsumexp(-lam * SECONDS_PER_MIN, b=h.mass_kg / h.mass_kg.sum())))


def _denoise(S: float) -> float:
    """Round-off (|S| < 1e-12 1/min, e.g. -ln(1 + 2e-16)) to an exact 0."""
    return 0.0 if abs(S) < 1e-12 else S


def S_eq321(h: Histories, mat: Material, size_basis: str = "particle") -> float:
    """Eq. (3.21): S = f (E - E_0) / E_b with the class average (mass-weighted) in the exponent, 1/min.

    Equal to Eq. (3.20) when Eq. (3.22) holds (small S or narrow energy dispersion)."""
    lam = loads_per_s(h, mat, size_basis)
    return float(np.average(lam, weights=h.mass_kg) * SECONDS_PER_MIN)


def S_eq323(h: Histories, mat: Material, x_mm: float | None = None) -> float:
    """Eq. (3.23): S = f (E - E_0) / E_b(x) with one representative size x for E_0 and E_b (1/min).

    x defaults to the upper sieve of the rocks' (first) size class (6.675 mm for the base case)."""
    x = float(h.class_size_mm(h.size_class.min())) if x_mm is None else float(x_mm)
    E0 = float(mat.E0(x))
    eff = np.where(h.ev_E >= mat.e_min_J_per_kg, np.maximum(h.ev_E - E0, 0.0), 0.0)
    s = np.bincount(h.ev_rock, weights=eff, minlength=h.n_rocks)
    return float(np.average(s, weights=h.mass_kg) / h.T_rec_s / float(mat.Eb(x)) * SECONDS_PER_MIN)


def S_eq320_many(h: Histories, materials, size_basis: str = "particle") -> np.ndarray:
    """Eq. (3.20) for many materials on the same energy data (1/min); one bincount per material."""
    x = h.sizes_mm(size_basis)
    w = h.mass_kg / h.mass_kg.sum()
    out = np.empty(len(materials))
    E, rock = h.ev_E, h.ev_rock
    for j, mat in enumerate(materials):
        E0 = mat.E0(x)
        eff = E - E0[rock]
        np.maximum(eff, 0.0, out=eff)
        if mat.e_min_J_per_kg > 0:
            eff[E < mat.e_min_J_per_kg] = 0.0
        lam = np.bincount(rock, weights=eff, minlength=h.n_rocks) / (mat.Eb(x) * h.T_rec_s)
        out[j] = _denoise(float(-logsumexp(-lam * SECONDS_PER_MIN, b=w)))   # stable -ln sum w e^-x
    return out


# ----------------------------------------------------------------------------- first-order plot
def first_order_fit(t_s, w, w_floor: float = 0.1) -> float:
    """S (1/min) from the slope of ln(w(t)/w(0)) vs t, Eq. (2.2), fitted through the origin.

    Uses the points up to the first one at or below w_floor (the thesis grinds until 10 % remain)."""
    t = np.asarray(t_s, float) / SECONDS_PER_MIN
    w = np.asarray(w, float) / float(w[0])
    below = np.flatnonzero(w <= w_floor)
    end = below[0] + 1 if len(below) else len(w)
    tt, yy = t[:end], np.log(np.maximum(w[:end], 1e-300))
    if end < 2 or not np.any(tt > 0):
        raise ValueError("first_order_fit needs at least two time points")
    sol = lstsq(tt[:, None], yy)[0]
    return _denoise(float(-sol[0]))


def first_order_scatter(t_s, w, t_check_s, n_particles: float, S_per_min: float, n_sim: int = 4000,
                        seed: int = 0, w_floor: float = 0.1) -> dict:
    """How straight a first-order plot is, against the scatter of a finite number of particles.

    Deviation of each checked point from the fitted line, z = (ln w + S t) / sqrt((1 - w) / (N w))
    (binomial scatter of ln w), and its largest |z|.  Because S is fitted to the same points and the
    points of one grind are correlated (a rock broken early stays broken), the reference distribution
    of max |z| is simulated: N particles that each break at the constant rate S (a pure death
    process, exactly first order) are observed at the same times t_s, fitted by the same rule
    (first_order_fit), and their max |z| at t_check_s computed.  Returns the observed max |z|, the
    simulated 95th percentile and the p-value P(max |z|_sim >= observed).  A p-value below 0.05 says
    the curve bends more than N particles explain.

    t_s, w: the curve (s, mass fraction, w[0] = 1); t_check_s: the points tested (e.g. cycle ends);
    n_particles: the effective number of top-size particles at t = 0; S_per_min: the fitted slope.
    """
    t = np.asarray(t_s, float)
    w = np.asarray(w, float) / float(np.asarray(w, float)[0])
    tc = np.asarray(t_check_s, float)
    n = max(1, int(round(float(n_particles))))

    def zmax(wc, S, n_scale):
        sig = np.sqrt(np.clip(1 - wc, 0, None) / (n_scale * np.maximum(wc, 1e-300)))
        z = (np.log(np.maximum(wc, 1e-300)) + S[..., None] * tc / SECONDS_PER_MIN) / np.where(sig > 0, sig, np.inf)
        return np.where(wc > 0, np.abs(z), 0.0).max(axis=-1)

    # the curve is a step function (it changes at each break): its value at or before each checked time
    wc_obs = w[np.searchsorted(t, tc, side="right") - 1]
    observed = float(zmax(wc_obs, np.asarray(S_per_min), float(n_particles)))   # the curve's own N_eff
    rng = np.random.default_rng(seed)
    # break times of n particles at rate S, observed at the curve's times: w_sim (n_sim, len(t))
    life = rng.exponential(SECONDS_PER_MIN / max(S_per_min, 1e-300), size=(n_sim, n))
    life.sort(axis=1)
    w_sim = 1.0 - np.stack([np.searchsorted(r, t, side="right") for r in life]) / n
    # first_order_fit, vectorised: through the origin, points up to the first one at or below w_floor
    tm = t / SECONDS_PER_MIN
    below = w_sim <= w_floor
    end = np.where(below.any(axis=1), below.argmax(axis=1) + 1, len(t))
    use = np.arange(len(t)) < end[:, None]
    y = np.log(np.maximum(w_sim, 1.0 / (2 * n)))
    S_sim = -(use * tm * y).sum(axis=1) / np.maximum((use * tm * tm).sum(axis=1), 1e-300)
    wc_sim = 1.0 - np.stack([np.searchsorted(r, tc, side="right") for r in life]) / n
    sims = zmax(wc_sim, S_sim, n)
    return {"max_abs_z": observed, "max_abs_z_95": float(np.quantile(sims, 0.95)),
            "p_value": float((sims >= observed).mean()), "n_sim": int(n_sim), "n_particles": n}


def time_grid_s(h: Histories, mat: Material, w_end: float = 0.05, n: int = 241,
                size_basis: str = "particle") -> np.ndarray:
    """Uniform grid from 0 to the time at which E_S without weakening falls to w_end (s).

    Rocks without any effective collision never break; if their mass fraction p is not below
    w_end, the grid ends where E_S is within 5 % of the way down to that plateau.  With no
    effective collision at all the grid spans one minute."""
    lam = loads_per_s(h, mat, size_basis)
    w = h.mass_kg / h.mass_kg.sum()
    plateau = float(w[lam <= 0].sum())
    if plateau >= 1.0 - 1e-12:
        return np.linspace(0.0, SECONDS_PER_MIN, n)
    target = w_end if plateau < 0.5 * w_end else plateau + 0.05 * (1.0 - plateau)
    f = lambda t: float(np.exp(-lam * t) @ w) - target  # noqa: E731
    hi = 1.0 / lam[lam > 0].max()
    while f(hi) > 0:
        hi *= 2.0
    return np.linspace(0.0, brentq(f, 0.0, hi, xtol=1e-9 * hi), n)


# ----------------------------------------------------------------------------- with weakening
def _padded(h: Histories, mat: Material):
    """Energies and times as (n_rocks, K) matrices (events below e_min dropped, padding tau = inf)."""
    keep = h.ev_E >= mat.e_min_J_per_kg
    rock, tau, E = h.ev_rock[keep], h.ev_tau_s[keep], h.ev_E[keep]
    counts = np.bincount(rock, minlength=h.n_rocks)
    K = int(counts.max()) if len(counts) and counts.max() > 0 else 0
    start = np.concatenate(([0], np.cumsum(counts)[:-1]))
    col = np.arange(len(rock)) - start[rock]
    Em = np.zeros((h.n_rocks, K))
    Tm = np.full((h.n_rocks, K), np.inf)
    Em[rock, col] = E
    Tm[rock, col] = tau
    return Em, Tm


@dataclass
class CollisionWalk:
    """Result of walking the cyclic collision histories of a set of rocks."""
    t_s: np.ndarray               # grid times
    log_survival: np.ndarray      # (n_rocks, n_t) expected log-survival (conditional damage path)
    break_time_s: np.ndarray      # (n_rocks,) time of breakage in the stochastic replay (inf: none)
    break_t10: np.ndarray         # (n_rocks,) t10 of the breaking collision (Eq. 3.13), nan if none
    n_steps: int


def walk_collisions(h: Histories, mat: Material, t_s, rng: np.random.Generator | None = None,
                    size_basis: str = "particle") -> CollisionWalk:
    """Per-collision walk over the cyclically repeated histories (§3.3, Eqs. 3.5, 3.9-3.13).

    Collision k of all rocks is processed at once (vectorised across rocks).  Along the way the
    expected log-survival sum_k -(E_k - E_0,k)^+ / E_b,k is accumulated, with Tavares-King damage
    after every effective collision if mat.gamma_D is set.  With rng, each effective collision of
    a still-unbroken rock also breaks it when a uniform random number is below P_B (§3.3); the
    damage path of unbroken rocks is the same, so the replay's expectation is exp(log_survival).
    """
    t = np.asarray(t_s, float)
    n = h.n_rocks
    Em, Tm = _padded(h, mat)
    K = Em.shape[1]
    x = h.sizes_mm(size_basis)
    E0 = mat.E0(x).astype(float).copy()
    Eb = mat.Eb(x).astype(float).copy()
    logS = np.zeros(n)
    out = np.zeros((n, len(t)))
    alive = np.ones(n, bool)
    tbreak = np.full(n, np.inf)
    t10 = np.full(n, np.nan)
    T = h.T_rec_s
    n_cycles = int(np.floor(t.max() / T)) + 1 if len(t) else 0
    cyc = np.floor(t / T).astype(int)
    rows = np.arange(n)
    steps = 0
    ln_f = -np.log1p(-mat.p_fracture)
    colmax = Em.max(axis=0) if K else np.zeros(0)    # a step with no energy above every E_0 is a no-op
    e0min = float(E0.min()) if n else 0.0
    for c in range(n_cycles):
        start_logS = logS.copy()
        hist = np.empty((n, K))
        if K and (c * T) <= t.max():
            for k in range(K):
                if colmax[k] <= e0min:
                    hist[:, k] = logS
                    continue
                eff = Em[:, k] - E0
                act = np.flatnonzero(eff > 0)
                if len(act):
                    ea = eff[act]
                    with np.errstate(divide="ignore"):
                        ratio = ea / Eb[act]
                    logS[act] -= ratio
                    if rng is not None:
                        live = alive[act]
                        u = rng.random(len(act))
                        brk = live & (u < -np.expm1(-ratio))
                        if brk.any():
                            ib = act[brk]
                            alive[ib] = False
                            tbreak[ib] = c * T + Tm[ib, k]
                            t10[ib] = t10_from_energy(Em[ib, k], E0[ib], Eb[ib], mat.M)
                    if mat.gamma_D is not None:
                        with np.errstate(divide="ignore", invalid="ignore"):
                            r = np.where(Eb[act] > 0, ea / (Eb[act] * ln_f), 1.0)
                        D = damage(r, mat.gamma_D)
                        Eb[act] *= 1.0 - D
                        E0[act] *= 1.0 - D
                        e0min = min(e0min, float(E0[act].min()))
                hist[:, k] = logS
                steps += 1
        sel = np.flatnonzero(cyc == c)
        for j in sel:
            cnt = (Tm <= t[j] - c * T).sum(axis=1)
            out[:, j] = np.where(cnt > 0, hist[rows, np.maximum(cnt - 1, 0)] if K else 0.0, start_logS)
    return CollisionWalk(t, out, tbreak, t10, steps)


def survival_collision(h: Histories, mat: Material, t_s, size_basis: str = "particle") -> np.ndarray:
    """E_S(t) with per-collision weakening on the cyclic histories (expectation of the replay)."""
    wk = walk_collisions(h, mat, t_s, None, size_basis)
    return np.exp(wk.log_survival).T @ (h.mass_kg / h.mass_kg.sum())


def survival_cumulative(h: Histories, mat: Material, t_s, size_basis: str = "particle") -> np.ndarray:
    """E_S(t) from basic energy data by Eqs. (3.14)-(3.17) on the cyclic histories.

    For each t: E_total = sum of (E_k - E_0)^+ over the collisions up to t (3.14); damage D from
    Eq. (3.15) with E_f,0 = fracture energy at 99 % of the initial E_b; E_0' = E_0 (1-D),
    E_b' = E_b (1-D); E'_total with E_0'; P_S = exp(-E'_total / E_b') (3.16, with the minus sign the
    survival probability needs); E_S = mass-weighted mean (3.17).  Without gamma_D, D = 0.
    """
    t = np.atleast_1d(np.asarray(t_s, float))
    x = h.sizes_mm(size_basis)
    E0 = mat.E0(x)
    Eb = mat.Eb(x)
    keep = h.ev_E >= mat.e_min_J_per_kg
    rock, tau, E = h.ev_rock[keep], h.ev_tau_s[keep], h.ev_E[keep]
    T = h.T_rec_s
    w = h.mass_kg / h.mass_kg.sum()
    Ef0 = fracture_energy(Eb, mat.p_fracture)
    out = np.empty(len(t))
    for j, tj in enumerate(t):
        nfull = np.floor(tj / T)
        mult = nfull + (tau <= tj - nfull * T)            # how often each event happened by t
        tot = np.bincount(rock, weights=mult * np.maximum(E - E0[rock], 0.0), minlength=h.n_rocks)
        if mat.gamma_D is not None:
            D = damage(tot / Ef0, mat.gamma_D)
            E0n, Ebn = E0 * (1 - D), Eb * (1 - D)
            tot = np.bincount(rock, weights=mult * np.maximum(E - E0n[rock], 0.0), minlength=h.n_rocks)
        else:
            Ebn = Eb
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(tot > 0, tot / Ebn, 0.0)
        out[j] = np.exp(-ratio) @ w
    return out


# ----------------------------------------------------------------------------- per-class table
@dataclass
class ClassRate:
    size_class: int
    size_mm: float                # upper sieve of the class
    n_rocks: int
    n_events: int
    S_eq320: float                # 1/min
    S_eq321: float
    S_eq323: float
    S_slope: float                # first-order slope without weakening
    S_slope_weak: float | None    # first-order slope with per-collision weakening
    S_slope_weak_cum: float | None  # with the Eqs. 3.14-3.17 procedure
    t_s: np.ndarray
    E_S: np.ndarray
    E_S_weak: np.ndarray | None
    E_S_weak_cum: np.ndarray | None

    def summary(self) -> dict:
        return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in self.__dict__.items()
                if not isinstance(v, np.ndarray)}


def class_rates(h: Histories, mat: Material, classes=None, n_t: int = 121, size_basis: str = "particle",
                weakening_methods=("collision", "cumulative")) -> list[ClassRate]:
    """S per size class by Eqs. (3.20), (3.21), (3.23) and the first-order slope, with/without weakening."""
    classes = h.classes() if classes is None else classes
    out = []
    nomat = mat.replace(gamma_D=None)
    for c in classes:
        hc = h.of_class(int(c))
        t = time_grid_s(hc, nomat, n=n_t, size_basis=size_basis)
        es = survival_no_weakening(hc, nomat, t, size_basis)
        ew = ewc = None
        sw = swc = None
        if mat.weakening:
            if "collision" in weakening_methods:
                ew = survival_collision(hc, mat, t, size_basis)
                sw = first_order_fit(t, ew)
            if "cumulative" in weakening_methods:
                ewc = survival_cumulative(hc, mat, t, size_basis)
                swc = first_order_fit(t, ewc)
        out.append(ClassRate(int(c), float(hc.class_size_mm(c)), hc.n_rocks, hc.n_events,
                             S_eq320(hc, nomat, size_basis), S_eq321(hc, nomat, size_basis),
                             S_eq323(hc, nomat), first_order_fit(t, es), sw, swc, t, es, ew, ewc))
    return out
