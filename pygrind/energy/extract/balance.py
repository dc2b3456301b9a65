"""The energy books of an extraction: dissipation TOTALS per contact kind and time block (not events),
the charge's mechanical energy and the contacts' stored elastic energy at each block's last frame.

Kinds (`BALANCE_KINDS`): rock-rock, ball-rock, rock-wall, ball-ball, ball-wall. Terms per kind
(`BALANCE_TERMS`): normal damping work (Eq. 3.4), tangential viscous work, tangential friction work
(the slip intervals' k_t s . slip and the sliding branches of an episode's ends; the spring energy lost
when a contact opens is counted as viscous), rolling-friction work. The normal and tangential totals
are the same reconstruction as the events (`ContactTracker`), booked per batch at the block of each
contact's last row, so the per-kind totals of a finished stream sum to the episodes' energies
exactly (rock-receiving part = Σ events).

Rolling friction (`rolling_friction cdt`, Eq. 2.49): torque -mu_r k_n δ R* w/|w| without its
component along the contact normal, w = w_i - w_j for a pair and w_i for a wall; its dissipated
work rate mu_r k_n δ R* |w_⊥|² / |w| is evaluated at every sampled row of the atoms dump and taken
over the row's sample interval (rectangle rule).

Blocks are whole numbers of the extractor's batches (`BATCH_FRAMES` frames): block k holds the work
of the sample intervals ending in steps [k B, (k+1) B), and the mechanical and elastic energies are
those at its last frame.  The LIGGGHTS sources of the rolling term: docs/energy.md (the energy books)."""
from __future__ import annotations

import numpy as np

from ..store import BALANCE_KINDS, BALANCE_MECH_COLUMNS as MECH_COLUMNS, BALANCE_TERMS, BalanceBooks
from .kinematics import Kinematics
from .reading import BATCH_FRAMES
from .tables import Particles
from .vec import any_nonzero, dot3, gather, norm2

#: target length of a balance block (s; the default thermo interval, so the balance's window can end
#: near the last interval of post/torque.txt); rounded to whole batches
BLOCK_TARGET_S = 0.01


def contact_kind(type_by_id: np.ndarray, ida: np.ndarray, idb: np.ndarray, type_ball: int) -> np.ndarray:
    """Index into BALANCE_KINDS of each contact (idb = -1 for a wall)."""
    wall = idb < 0
    ball_a = type_by_id[ida] == type_ball
    ball_b = ~wall & (type_by_id[np.maximum(idb, 0)] == type_ball)
    n_ball = ball_a.astype(np.int64) + ball_b
    return np.where(wall, np.where(ball_a, 4, 2), np.where(n_ball == 2, 3, np.where(n_ball == 1, 1, 0)))


def rolling_power(kin: Kinematics, row_steps, ida, idb, e_line, mu_r, kn, delta, radius_by_id):
    """(rows with a kinematics frame, rolling-friction power (W) of those rows) for LIGGGHTS' cdt model
    (module docstring)."""
    steps = kin.steps
    k = np.minimum(np.searchsorted(steps, row_steps), len(steps) - 1)
    ok = steps[k] == row_steps
    k, ida, idb, e_line = k[ok], ida[ok], idb[ok], e_line[ok]
    pair = idb >= 0
    w = gather(kin.omega, k, ida)
    if pair.all():
        w -= gather(kin.omega, k, idb)
    elif pair.any():
        p = np.flatnonzero(pair)
        w[p] -= gather(kin.omega, k[p], idb[p])
    r_a, r_b = radius_by_id[ida], radius_by_id[np.maximum(idb, 0)]
    r_star = np.where(pair, r_a * r_b / np.where(pair, r_a + r_b, 1.0), r_a)
    w_mag2 = norm2(w)
    w_perp2 = w_mag2 - dot3(w, e_line) ** 2 * np.where(any_nonzero(e_line), 1.0, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(w_mag2 > 0, mu_r[ok] * kn[ok] * delta[ok] * r_star * np.maximum(w_perp2, 0.0)
                     / np.sqrt(np.where(w_mag2 > 0, w_mag2, 1.0)), 0.0)
    return ok, np.maximum(p, 0.0)


def mechanical_energy(kin: Kinematics, k: int, parts: Particles, gravity_m_s2) -> tuple[float, float, float]:
    """(translational, rotational kinetic, potential energy (J)) of the charge at kinematics frame k:
    ½ m v², ½ I w² (solid spheres, I = 2/5 m R²), -m g·x (NaN without gravity)."""
    m, r = parts.mass_by_id, parts.radius_by_id
    v, w, x = kin.v[k], kin.omega[k], kin.x[k]
    ke = 0.5 * float((m * (v * v).sum(axis=1)).sum())
    kr = 0.5 * float((0.4 * m * r * r * (w * w).sum(axis=1)).sum())
    pe = float("nan") if gravity_m_s2 is None else -float((m * (x @ np.asarray(gravity_m_s2, float))).sum())
    return ke, kr, pe


BalanceTotals = BalanceBooks


class BalanceBook:
    """Accumulates the books of one extraction (fed by the trackers and the driver)."""

    def __init__(self, parts: Particles, type_ball: int, every: int, dt_s: float, gravity_m_s2=None,
                 block_target_s: float = BLOCK_TARGET_S):
        self.parts, self.type_ball, self.every, self.gravity = parts, type_ball, every, gravity_m_s2
        batch_steps = BATCH_FRAMES * every
        self.block_steps = batch_steps * max(1, int(round(block_target_s / (batch_steps * dt_s))))
        self.terms: dict[int, np.ndarray] = {}
        self.mech: dict[int, list] = {}          # block -> [step, ke, kr, pe]
        self.elastic: dict[tuple, tuple] = {}    # (tracker, block) -> (step, J)
        self.initial: list | None = None         # [step, ke, kr, pe]
        self.initial_elastic: dict = {}          # tracker -> J at the stream's first frame
        self.wall_work: dict[int, tuple] = {}     # block -> the walls' work F . v_wall, Ω . (x_c x F) (J)

    def _add(self, frame: np.ndarray, kind: np.ndarray, term: int, energy: np.ndarray) -> None:
        if not len(energy):
            return
        block = frame * self.every // self.block_steps
        for b in np.unique(block):
            sel = block == b
            acc = self.terms.setdefault(int(b), np.zeros((len(BALANCE_KINDS), len(BALANCE_TERMS))))
            acc[:, term] += np.bincount(kind[sel], energy[sel], len(BALANCE_KINDS))

    def add_contacts(self, ida, idb, frame, d_normal, d_viscous, d_friction) -> None:
        """Energy growth of contacts in a batch (J), each booked at the block of `frame` (its last row)."""
        kind = contact_kind(self.parts.type_by_id, ida, idb, self.type_ball)
        for term, e in enumerate((d_normal, d_viscous, d_friction)):
            self._add(frame, kind, term, e)

    def add_rolling(self, ida, idb, frame, energy) -> None:
        """Rolling-friction work of rows (J), booked at each row's frame."""
        self._add(frame, contact_kind(self.parts.type_by_id, ida, idb, self.type_ball), 3, energy)

    def add_wall_work(self, frame, energy, torque_energy) -> None:
        """The walls' work on the particles over rows' sample intervals (J), and the same from the
        torque about the axis at the contact point, booked at each row's frame."""
        block = frame * self.every // self.block_steps
        for b in np.unique(block):
            sel = block == b
            old = self.wall_work.get(int(b), (0.0, 0.0))
            self.wall_work[int(b)] = (old[0] + float(energy[sel].sum()), old[1] + float(torque_energy[sel].sum()))

    def add_elastic(self, tracker: str, step: int, energy_J: float, first: bool) -> None:
        """The stored spring energy of a tracker's contacts at `step` (the batch's last frame, or the
        stream's first frame with first=True)."""
        if first:
            self.initial_elastic[tracker] = energy_J
        self.elastic[(tracker, step // self.block_steps)] = (step, energy_J)

    def add_kinematics(self, kin: Kinematics | None) -> None:
        """The charge's mechanical energy at the first frame ever and at each block's last frame seen."""
        if kin is None or not len(kin.steps):
            return
        if self.initial is None:
            self.initial = [int(kin.steps[0]), *mechanical_energy(kin, 0, self.parts, self.gravity)]
        blocks = kin.steps // self.block_steps
        for b in np.unique(blocks):
            k = int(np.nonzero(blocks == b)[0][-1])
            self.mech[int(b)] = [int(kin.steps[k]), *mechanical_energy(kin, k, self.parts, self.gravity)]

    def totals(self) -> BalanceTotals | None:
        """The books as arrays; None if nothing was booked."""
        keys = sorted(set(self.terms) | set(self.mech))
        if not keys:
            return None
        index = np.arange(keys[0], keys[-1] + 1)
        terms = np.stack([self.terms.get(int(b), np.zeros((len(BALANCE_KINDS), len(BALANCE_TERMS))))
                          for b in index])
        mech = np.full((len(index), len(MECH_COLUMNS)), np.nan)
        last = np.full(len(index), -1, np.int64)
        for i, b in enumerate(index):
            if int(b) in self.mech:
                step, *energies = self.mech[int(b)]
                last[i] = step
                mech[i, :3] = energies
                els = [e for (_, bb), (s, e) in self.elastic.items() if bb == b and s == step]
                mech[i, 3] = float(sum(els)) if els else np.nan
        init = self.initial or [-1, np.nan, np.nan, np.nan]
        init_mech = np.array([*init[1:], float(sum(self.initial_elastic.values())) if self.initial_elastic
                              else np.nan])
        wall = np.array([self.wall_work.get(int(b), (0.0, 0.0)) for b in index]) if self.wall_work else None
        return BalanceTotals(self.block_steps, index, last, terms, mech, int(init[0]), init_mech, wall)
