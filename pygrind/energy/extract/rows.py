"""Typed per-row arrays of the contact tracker: the decoded rows of a batch (`ContactRows`), the
state carried for each contact still open (`OpenContacts`); the completed episodes are
:class:`pygrind.energy.bookkeeping.Episodes`."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .vec import take_rows


@dataclass
class ContactRows:
    """One row per contact and frame, in canonical order (pairs: ida < idb, vectors on a)."""
    key: np.ndarray          # contact key: ida 2^31 + idb (pair), ida 64 + mesh index (wall)
    ida: np.ndarray          # atom id of particle a
    idb: np.ndarray          # atom id of particle b, -1 for a wall
    law: np.ndarray          # type-pair index into the LawTable
    frame: np.ndarray        # frame number: step // every (t = frame every dt)
    fn: np.ndarray           # (n, 3) dumped normal force on a (N), along the line of centres
    ft: np.ndarray           # (n, 3) dumped tangential force on a (N)
    shear: np.ndarray        # (n, 3) shear history: the tangential spring's displacement (m)
    rel_acc: np.ndarray      # (n, 3) a_a - a_b (m/s²; zeros without accelerations)
    rot_acc: np.ndarray      # (n, 3) R_a alpha_a + R_b alpha_b (m/s²)
    delta: np.ndarray        # normal overlap (m)
    vt_trans: np.ndarray     # (n, 3) translational part of the measured tangential velocity (m/s)
    vt_rot: np.ndarray       # (n, 3) rotational part, to be multiplied by the sign of F_n (m/s)
    vn_meas: np.ndarray      # measured (v_a - v_b) . fn/|fn| (m/s; NaN without the atoms dump)

    def __len__(self) -> int:
        return len(self.key)

    def take(self, index) -> "ContactRows":
        """The rows at `index` (an index array, mask or slice)."""
        if isinstance(index, slice):
            return ContactRows(*(getattr(self, name)[index] for name in _ROW_FIELDS))
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        return ContactRows(*(take_rows(getattr(self, name), index) for name in _ROW_FIELDS))

    @staticmethod
    def concat(first: "ContactRows", second: "ContactRows") -> "ContactRows":
        return ContactRows(*(np.concatenate([getattr(first, name), getattr(second, name)])
                             for name in _ROW_FIELDS))

    @classmethod
    def empty(cls) -> "ContactRows":
        ints = [np.zeros(0, np.int64) for _ in range(5)]
        v3 = [np.zeros((0, 3)) for _ in range(5)]
        return cls(*ints, *v3, np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


_ROW_FIELDS = tuple(f.name for f in fields(ContactRows))


@dataclass
class OpenContacts:
    """Each contact still open after a batch: its last row, the state derived for that row (kept
    exactly: a carried row is not re-derived) and its episode's sums so far."""
    rows: ContactRows
    u: np.ndarray            # approach speed dδ/dt at the last row (m/s)
    sign: np.ndarray         # sign of the normal force at the last row
    slip: np.ndarray         # the last row slid
    vt: np.ndarray           # |v_t| at the last row (m/s), NaN where no stick sample anchors it
    vv: np.ndarray           # (n, 3) relative tangential velocity at the last row (m/s)
    pvisc: np.ndarray        # viscous power of the last row (W)
    ffric: np.ndarray        # friction force of the last row (N)
    J: np.ndarray            # friction impulse since the episode's start (N s)
    t_start: np.ndarray      # episode start (s)
    e_n: np.ndarray          # normal work so far (J)
    e_t: np.ndarray          # tangential work so far (J)
    v_imp: np.ndarray        # impact speed (m/s)
    dmax: np.ndarray         # largest overlap so far (m)
    unanch: np.ndarray       # a sliding row without a stick anchor was seen

    @property
    def n(self) -> int:
        return len(self.rows)

    @classmethod
    def empty(cls) -> "OpenContacts":
        z = np.zeros(0)
        no = np.zeros(0, bool)
        return cls(ContactRows.empty(), z, z, no, z, np.zeros((0, 3)), z, z, z, z, z, z, z, z, no)
