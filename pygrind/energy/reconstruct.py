"""Contact dissipation between dump samples, from the known linear spring-dashpot law (§2.2, §3.3;
its constants and force law: :mod:`pygrind.contact_law`).

Normal direction, per contact (LIGGGHTS hooke/stiffness with absolute damping):
    F_n = k_n δ + C_n u,   u = dδ/dt (approach speed)            (Eq. 2.40 with Eqs. 2.41, 2.44)
so each sample gives u = (F_n - k_n δ) / C_n exactly, and the normal damping work of Eq. (3.4) is
    E_n = ∫ F_d v_rel,n dt = ∫ C_n u² dt.
Between two samples (t_a, t_b = t_a + h) δ(t) is taken in the span of the law's own solutions,
span{e^{-a t} cos ω_d t, e^{-a t} sin ω_d t, 1, t}, fitted to (δ_a, u_a, δ_b, u_b); then
∫_a^b u² dt = dᵀ Q d with a 4x4 matrix Q per type pair and h (Gauss-Legendre).  Before the first and
after the last sample the free oscillator is integrated to δ = 0: the touch time, the impact speed
and the damping work of the partial intervals.

Tangential direction (`tangential_model_history.h`): stick while k_t |s| <= mu |F_n|, with
F_t = -k_t s - C_t v_t, so the viscous power is |F_t + k_t s|²/C_t; over an interval with a slip at
either end the dissipation is k_t s̄ . (s_a + ∫v_t dt - s_b), friction force times slip (§3.3).
While slipping, |v_t| is carried from the nearest stick sample with the sliding deceleration
mu|F_n| / m_t, m_t = (2/7) m*; a contact that slips at every sample gets friction work 0 (counted in
the run's attrs).

Why the span is exact for a binary collision, how a slip is detected and the sliding speed carried:
docs/energy.md (reconstruction between samples)."""
from __future__ import annotations

import math

import numpy as np

from ..contact_law import Law

_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)   # partial intervals (< one sample interval)


def _basis(t, a, w, h, w2=None):
    """Basis values and time derivatives at t (arrays), shape (4, len(t)).

    Homogeneous solutions of m x'' + c x' + k x = 0 (a = c/2m, w² = k/m - a²): e^{-at} cos/sin(w t)
    when underdamped, e^{-at} cosh/sinh(|w| t) when overdamped (w2 < 0), plus 1 and t/h.
    """
    e = np.exp(-a * t)
    if w2 is not None and w2 < 0:
        wo = math.sqrt(-w2)
        c, s = np.cosh(wo * t), np.sinh(wo * t)
        dc, ds = wo * s, wo * c
    else:
        c, s = np.cos(w * t), np.sin(w * t)
        dc, ds = -w * s, w * c
    f = np.array([e * c, e * s, np.ones_like(t), t / h])
    df = np.array([e * (dc - a * c), e * (ds - a * s), np.zeros_like(t), np.full_like(t, 1.0 / h)])
    return f, df


def interval_form(law: Law, h: float) -> np.ndarray:
    """Q (4x4) with ∫_0^h u(t)² dt = dᵀ Q d, d = (δ_a, u_a, δ_b, u_b); δ(t) in the law's span."""
    a, w, w2 = law.decay_rate, law.omega_d, law.omega_d2_signed
    f0, d0 = _basis(np.array([0.0]), a, w, h, w2)
    f1, d1 = _basis(np.array([h]), a, w, h, w2)
    M = np.vstack([f0[:, 0], d0[:, 0], f1[:, 0], d1[:, 0]])   # data = M @ coeff
    t = 0.5 * h * (_GL_X + 1)
    _, dq = _basis(t, a, w, h, w2)
    G = (dq * (0.5 * h * _GL_W)) @ dq.T
    Minv = np.linalg.inv(M)
    Q = Minv.T @ G @ Minv
    return 0.5 * (Q + Q.T)


def interval_form_discrete(law: Law, dt: float, k: int) -> np.ndarray:
    """Q (4x4) with sum_{steps n in (a, b]} w_n (w_n + w_{n+1})/2 dt = dᵀ Q d over an interval of k
    steps (h = k dt), w_n = u(t_n - dt/2) of the reconstructed δ(t): LIGGGHTS' own discrete damping
    work (see `discrete_end`) of the unsampled steps, evaluated on the law-based reconstruction.
    Q is not positive definite (w_n w_{n+1} < 0 is possible): for data the law cannot join the
    caller falls back to the trapezoid (pygrind.energy.extract)."""
    h = k * dt
    a, w, w2 = law.decay_rate, law.omega_d, law.omega_d2_signed
    f0, d0 = _basis(np.array([0.0]), a, w, h, w2)
    f1, d1 = _basis(np.array([h]), a, w, h, w2)
    M = np.vstack([f0[:, 0], d0[:, 0], f1[:, 0], d1[:, 0]])
    j = np.arange(1, k + 1)
    _, dm = _basis((j - 0.5) * dt, a, w, h, w2)      # w_n
    _, dp = _basis((j + 0.5) * dt, a, w, h, w2)      # w_{n+1}
    G = dt * (dm @ dm.T + 0.5 * (dm @ dp.T + dp @ dm.T)) / 2
    Minv = np.linalg.inv(M)
    Q = Minv.T @ G @ Minv
    return 0.5 * (Q + Q.T)


def step_dissipation(delta, u, kn, cn, m_star, dt):
    """LIGGGHTS' damping work D_n = C_n w_n (w_n + w_{n+1})/2 dt of a sampled step n (J)."""
    w = half_step_speed(delta, u, kn, cn, m_star, dt)
    w1 = w - dt * (kn * delta + cn * w) / m_star
    return cn * w * 0.5 * (w + w1) * dt


def interval_energy(Q: np.ndarray, cn, d_a, u_a, d_b, u_b, law=None) -> np.ndarray:
    """C_n ∫ u² dt over sample intervals (J): C_n dᵀ Q d, d = (δ_a, u_a, δ_b, u_b) per interval. Q is
    (4, 4), (n, 4, 4) per interval, or with `law` (an index per interval) a table (n_laws, 4, 4)
    indexed by it (no (n, 4, 4) copy).

    Written out as the sum of the 16 terms (d_i Q_ij) d_j in row-major order onto +0: the bits of
    np.einsum("ni,nij,nj->n", d, Q, d) (its order; tests/test_energy_extract.py checks), ~3x faster."""
    d = [np.asarray(x, float) for x in (d_a, u_a, d_b, u_b)]
    Q = np.asarray(Q, float)
    if law is not None:
        q = Q.reshape(len(Q), 16).take(np.asarray(law), axis=0)     # (n, 16): one gather

        def entry(i, j):
            return q[:, 4 * i + j]
    elif Q.ndim == 2:
        def entry(i, j):
            return Q[i, j]
    else:
        def entry(i, j):
            return Q[:, i, j]
    acc = None
    for i in range(4):
        for j in range(4):
            term = d[i] * entry(i, j)
            term *= d[j]
            if acc is None:
                acc = term
            else:
                acc += term
    acc += 0.0
    return np.asarray(cn) * acc


def free_to_touch(delta, u, a, w, h, backward: bool, n_grid: int = 48):
    """Integrate the free oscillator from a sample (δ, u) to δ = 0, at most h away.

    Vectorised over contacts (a, w arrays per contact). Returns (tau, u_touch, int_u2): the time
    from the sample to the touch (or h if δ stays > 0), the approach speed there and ∫ u² dt.
    Eq. (3.4) partial interval: multiply int_u2 by C_n.
    """
    delta, u, a, w, h = (np.asarray(x, float) for x in (delta, u, a, w, np.broadcast_to(h, np.shape(delta))))
    n = len(delta)
    if n == 0:
        z = np.zeros(0)
        return z, z, z
    sgn = -1.0 if backward else 1.0
    A = delta
    B = (u + a * delta) / w

    def x_and_v(tt):  # tt: (n, k) signed times
        aa, ww = a[:, None], w[:, None]
        e = np.exp(-aa * tt)
        c, s = np.cos(ww * tt), np.sin(ww * tt)
        x = e * (A[:, None] * c + B[:, None] * s)
        v = e * ((B[:, None] * ww - aa * A[:, None]) * c - (A[:, None] * ww + aa * B[:, None]) * s)
        return x, v

    g = np.linspace(0.0, 1.0, n_grid)[None, :] * h[:, None]
    x, _ = x_and_v(sgn * g)
    neg = x <= 0
    neg[:, 0] = False
    has = neg.any(axis=1)
    k = np.where(has, neg.argmax(axis=1), n_grid - 1)
    rows = np.arange(n)
    lo, hi = g[rows, np.maximum(k - 1, 0)], g[rows, k]
    tau = np.where(has, hi, h)
    # bisection refine of the root in [lo, hi]
    lo_, hi_ = lo.copy(), hi.copy()
    for _ in range(30):
        mid = 0.5 * (lo_ + hi_)
        xm, _ = x_and_v((sgn * mid)[:, None])
        pos = xm[:, 0] > 0
        lo_ = np.where(pos, mid, lo_)
        hi_ = np.where(pos, hi_, mid)
    tau = np.where(has, 0.5 * (lo_ + hi_), tau)
    q = 0.5 * (_GL_X + 1)
    tt = sgn * tau[:, None] * q[None, :]
    _, v = x_and_v(tt)
    int_u2 = (v ** 2 * _GL_W[None, :]).sum(axis=1) * 0.5 * tau
    _, vt = x_and_v((sgn * tau)[:, None])
    return tau, vt[:, 0], int_u2


def _row_norm(a: np.ndarray) -> np.ndarray:
    """np.sqrt((a ** 2).sum(axis=1)) of an (n, 3) array, written out (the same bits: numpy adds the
    three squares in order)."""
    out = a[:, 0] * a[:, 0]
    out += a[:, 1] * a[:, 1]
    out += a[:, 2] * a[:, 2]
    return np.sqrt(out, out=out)


def tangential_state(fn_dump, fn_dyn, ft, shear, kt, ct, mu, tol: float = 2e-4, band: float = 2e-3):
    """Per sample: (slip, speed known, viscous power (W), |v_t| (m/s, nan where unknown), friction
    force (N, the spring force k_t|s| where sliding, else 0)).

    The dump re-evaluates the contact at the end of the step (full-step velocities, history not
    updated), while the step used F_n,dyn (half-step velocities). LIGGGHTS slid in the step iff it
    clipped the spring to k_t|s| = mu|F_n,dyn|, F_t = -k_t s (no viscous term); in stick
    k_t|s| < mu|F_n,dyn|. The dumped F_t took either the stick branch, F_t = -k_t s - C_t v_t,
    which gives v_t exactly, or the slip branch (|F_t| = mu|F_n| of the dump), which hides v_t. A
    sample counts as sliding when k_t|s| >= (1 - `band`) mu|F_n,dyn|: `band` covers the dump's
    rounding and the second-order error of F_n,dyn (exact to 1e-6 in tests/test_energy_sliding.py).
    With the binary-contact F_n,dyn of `half_step_speed` (no accelerations), ~2 % off for resting
    contacts, no band is right: a wide one charges near-limit stick the friction power (up to 5x the
    viscous work), a narrow one hides slip. Viscous power |F_t + k_t s|²/C_t counts only in stick.
    Without tangential damping (C_t = 0) no sample has a known v_t (the caller measures it from the
    atoms dump) and none has viscous power.
    """
    ft = np.asarray(ft)
    shear = np.asarray(shear)
    kt = np.asarray(kt, float)
    ct = np.asarray(ct, float)
    r = np.empty(np.broadcast_shapes(ft.shape, shear.shape))
    for c in range(3):     # ft + kt[:, None] * shear, column by column (the same bits, faster)
        np.multiply(kt, shear[:, c], out=r[:, c])
        np.add(ft[:, c], r[:, c], out=r[:, c])
    rmag = _row_norm(r)
    ks = kt * _row_norm(shear)
    fmag = _row_norm(ft)
    lim_dyn = np.asarray(mu) * np.abs(fn_dyn)
    lim_re = np.asarray(mu) * np.abs(fn_dump)
    # slip branch of the re-evaluation: |F_t| = mu |F_n,dump| with the spring over the limit
    re_slip = (ks > lim_re * (1 - tol)) & (np.abs(fmag - lim_re) <= tol * np.maximum(lim_re, 1e-300))
    damped = ct > 0          # C_t = 0: F_t = -k_t s in stick too, and v_t is hidden (no viscous power)
    known = ~re_slip & damped
    ct_or_inf = np.where(damped, ct, np.inf)
    vt = np.where(known, rmag / ct_or_inf, np.nan)
    slip = (ks > 0) & (re_slip | (ks >= lim_dyn * (1 - band)))
    p_visc = np.where(slip | ~known, 0.0, rmag ** 2 / ct_or_inf)
    f_fric = np.where(slip, ks, 0.0)
    return slip, known, p_visc, vt, f_fric


def fill_slip_speeds(seg_start: np.ndarray, slip: np.ndarray, vt: np.ndarray, impulse: np.ndarray,
                     m_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|v_t| on slip samples from the nearest stick sample of the same contact (vectorised).

    Rows are grouped in contacts (seg_start marks each contact's first row), time-ordered. impulse =
    cumulative friction impulse mu|F_n| dt of the contact up to each row (N s). Sliding decelerates
    the tangential relative motion, d|v_t|/dt = -mu|F_n|/m_t: forward from the previous stick row
    v = max(0, v_prev - (J - J_prev)/m_t), else backward from the next one v = v_next + (J_next - J)/m_t.
    Returns (speed per row, unanchored flag per row: no stick row in its contact, index of the
    anchoring stick row per row (itself for stick rows, -1 when unanchored)).
    """
    n = len(slip)
    idx = np.arange(n)
    seg_id = np.cumsum(seg_start) - 1
    stick = ~slip
    prev = np.maximum.accumulate(np.where(stick, idx, -1))
    first_of_seg = np.nonzero(seg_start)[0][seg_id]
    prev_ok = prev >= first_of_seg
    nxt = np.minimum.accumulate(np.where(stick, idx, n)[::-1])[::-1]
    seg_end = np.append(np.nonzero(seg_start)[0][1:], n)[seg_id]
    nxt_ok = nxt < seg_end
    pc, nc = np.clip(prev, 0, n - 1), np.clip(nxt, 0, n - 1)
    fwd = np.maximum(vt[pc] - (impulse - impulse[pc]) / m_t, 0.0)
    bwd = vt[nc] + (impulse[nc] - impulse) / m_t
    out = np.where(stick, vt, np.where(prev_ok, fwd, np.where(nxt_ok, bwd, 0.0)))
    unanchored = slip & ~prev_ok & ~nxt_ok
    anchor = np.where(stick, idx, np.where(prev_ok, pc, np.where(nxt_ok, nc, -1)))
    return out, unanchored, anchor


def half_step_speed(delta, u, kn, cn, m_star, dt):
    """w_n = u_{n-1/2}, the speed LIGGGHTS' damping force used at step n (velocity Verlet: the force
    is evaluated after the drift, with the half-step velocity), from the dumped full-step state
    (δ_n, u_n) of a binary contact: u_n = w_n - dt F_n / (2 m*), F_n = kn δ_n + cn w_n."""
    return (u + dt * kn * delta / (2 * m_star)) / (1 - cn * dt / (2 * m_star))


def discrete_end(delta, u, kn, cn, m_star, dt, max_steps: int, backward: bool):
    """Leapfrog steps of a free binary contact from a dumped sample (δ_n, u_n) to separation.

    LIGGGHTS' damping dissipates, per contact step n, D_n = C_n w_n (w_n + w_{n+1})/2 dt (the work
    of F_d,n over the drift (δ_{n+1} - δ_{n-1})/2 of velocity Verlet; this sum reproduces the
    kinetic energy lost in a binary impact to 1e-6, the spring's share being < 0.1 %). Backward:
    steps n0 .. n-1 before the sample (w_{n0} = the approach speed before the touch); forward:
    steps n+1 .. N after it. Vectorised over contacts. Returns (steps, energy_J, w_touch, tau_s):
    w_touch = the speed before the first (backward) or after the last (forward) contact step, and
    tau_s = time from the touch (backward) to the sample, or from the sample to the separation,
    with the crossing of δ = 0 interpolated inside its drift.
    """
    delta, u, kn, cn, m = (np.asarray(x, float) for x in (delta, u, kn, cn, m_star))
    w = half_step_speed(delta, u, kn, cn, m, dt)
    nsteps = np.zeros(len(delta), np.int64)
    E = np.zeros(len(delta))
    if backward:
        # (δ_k, w_k) -> δ_{k-1} = δ_k - dt w_k ; w_{k-1} = (w_k + dt kn δ_{k-1}/m)/(1 - dt cn/m)
        d_k, w_k = delta.copy(), w.copy()
        alive = np.ones(len(delta), bool)
        dt_kn, damp = dt * kn, 1 - dt * cn / m        # (loop invariants, the same bits)
        for _ in range(max_steps):
            d_p = d_k - dt * w_k
            inside = alive & (d_p > 0)
            if not inside.any():
                break
            w_p = (w_k + dt_kn * d_p / m) / damp
            E = np.where(inside, E + cn * w_p * 0.5 * (w_p + w_k) * dt, E)
            nsteps += inside
            d_k = np.where(inside, d_p, d_k)
            w_k = np.where(inside, w_p, w_k)
            alive = inside
        frac = np.clip(d_k / np.maximum(dt * w_k, 1e-300), 0.0, 1.0)
        return nsteps, E, w_k, (nsteps + frac) * dt
    # forward: w_{k+1} = w_k - dt F_k/m ; δ_{k+1} = δ_k + dt w_{k+1}
    d_k, w_k = delta.copy(), w.copy()
    w_k1 = w_k - dt * (kn * d_k + cn * w_k) / m
    alive = np.ones(len(delta), bool)
    for _ in range(max_steps):
        d_n = d_k + dt * w_k1
        inside = alive & (d_n > 0)
        if not inside.any():
            break
        w_n2 = w_k1 - dt * (kn * d_n + cn * w_k1) / m
        E = np.where(inside, E + cn * w_k1 * 0.5 * (w_k1 + w_n2) * dt, E)
        nsteps += inside
        d_k = np.where(inside, d_n, d_k)
        w_k = np.where(inside, w_k1, w_k)
        w_k1 = np.where(inside, w_n2, w_k1)
        alive = inside
    frac = np.clip(d_k / np.maximum(-dt * w_k1, 1e-300), 0.0, 1.0)
    return nsteps, E, w_k1, (nsteps + frac) * dt


def spring_steps(x, v, k, c, m, dt, nsteps, backward: bool):
    """LIGGGHTS' own leapfrog steps of a free linear spring-dashpot m x'' = -k x - c x' from a dumped
    full-step sample (x, v), vectors (n, 3), over `nsteps` steps per row (backward: the steps before
    the sample; forward: the steps after it). Used for the tangential spring of a stick contact
    between its touch and first sample and between its last sample and separation (m = m_t,
    k = k_t, c = C_t), as `discrete_end` is for the normal direction.

    Half-step speed w_n = (v_n + dt k x_n / 2m) / (1 - c dt / 2m); backward
    x_{n-1} = x_n - dt w_n, w_{n-1} = (w_n + dt k x_{n-1} / m) / (1 - c dt / m); forward
    w_{n+1} = w_n - dt (k x_n + c w_n) / m, x_{n+1} = x_n + dt w_{n+1}. Step n dissipates
    c w_n . (w_n + w_{n+1}) / 2 dt. Returns (energy (J) of those steps, x at the far end (m)).
    """
    x, v = np.array(x, float, ndmin=2), np.array(v, float, ndmin=2)
    # component-major (3, n) copies: the per-row constants broadcast along the long axis (the same
    # element-wise arithmetic as on (n, 3) rows with (n, 1) constants, several times faster)
    x, v = x.T.copy(), v.T.copy()
    k, c, m = (np.asarray(q, float) for q in (k, c, m))
    nsteps = np.asarray(nsteps, np.int64)
    w = (v + dt * k * x / (2 * m)) / (1 - c * dt / (2 * m))
    E = np.zeros(x.shape[1])
    xk, wk = x, w
    dt_k, damp = dt * k, 1 - c * dt / m            # (loop invariants, the same bits)
    for step in range(int(nsteps.max(initial=0))):
        on = step < nsteps
        if backward:
            xp = xk - dt * wk
            wp = (wk + dt_k * xp / m) / damp
            p = c * wp * 0.5 * (wp + wk)
        else:
            wn = wk - dt * (k * xk + c * wk) / m
            xp = xk + dt * wn
            wn2 = wn - dt * (k * xp + c * wn) / m
            p = c * wn * 0.5 * (wn + wn2)
            wp = wn
        e = p[0] + p[1]          # = p.sum over the components, in numpy's order
        e += p[2]
        e += 0.0
        E += np.where(on, e * dt, 0.0)
        xk = np.where(on, xp, xk)
        wk = np.where(on, wp, wk)
    return E, np.ascontiguousarray(xk.T)


def hermite_peak(d_a, u_a, d_b, u_b, h):
    """Largest δ on [t_a, t_a + h] of the cubic Hermite interpolant of (δ, dδ/dt) at both ends (m);
    the peak overlap between samples where the approach speed changes sign."""
    d_a, u_a, d_b, u_b = (np.asarray(x, float) for x in (d_a, u_a, d_b, u_b))
    # δ(s) = c0 + c1 s + c2 s² + c3 s³, s in [0, 1]
    c0, c1 = d_a, u_a * h
    c2 = 3 * (d_b - d_a) - (2 * u_a + u_b) * h
    c3 = 2 * (d_a - d_b) + (u_a + u_b) * h
    A, B, C = 3 * c3, 2 * c2, c1
    disc = np.maximum(B * B - 4 * A * C, 0.0)
    sq = np.sqrt(disc)
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(np.abs(A) > 1e-300, (-B + sq) / (2 * A), -C / np.where(B == 0, np.inf, B))
        r2 = np.where(np.abs(A) > 1e-300, (-B - sq) / (2 * A), -1.0)
    best = np.maximum(d_a, d_b)
    for r in (r1, r2):
        r = np.where(np.isfinite(r) & (r > 0) & (r < 1), r, 0.0)
        best = np.maximum(best, c0 + c1 * r + c2 * r ** 2 + c3 * r ** 3)
    return best
