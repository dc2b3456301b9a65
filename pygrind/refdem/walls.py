"""Analytic drum for the reference DEM: the exact shapes the STL mesh approximates (§3.1, Fig. 3.1).

Surfaces (element ids): 0 the shell, a circle of radius R about the y axis; 1 the end cap y = 0;
2 the end cap y = L; 3 + k lifter k, an isosceles trapezoid prism along y (its two sides and its top;
the base chord lies inside the shell and is never touched).  Corners come from
:meth:`pygrind.geometry.DrumGeometry.lifter_polygons` at the current drum rotation.

Against LIGGGHTS: with ``mill.shell_wall = 'cylinder'`` (the default) LIGGGHTS' shell is the same
circle (:func:`pygrind.engine.deck.cylinder_wall_omega`); with ``'facets'`` it is a polygon whose
facet middles lie R (1 - cos(pi/n)) inside the circle, n the facets per turn
(:func:`shell_facet_deviation_m`), which run.py records in summary.json
(``shell_facet_deviation_m``).  Figures: docs/validation.md (cross-check).

The drum turns with angular velocity vector -omega y_hat (polar angles from +x towards +z grow), so a
wall point p has velocity (-omega p_z, 0, omega p_x); the end caps turn with the shell.

Two searches give the same contacts with the same numbers: :meth:`AnalyticDrum.contact_rows` tests
given particles against every surface they can reach (behind :meth:`AnalyticDrum.contacts`), and
:meth:`AnalyticDrum.touching` tests per-surface candidate lists (:meth:`AnalyticDrum.surface_candidates`,
narrowed by :meth:`AnalyticDrum.refine`), which the engine keeps between rebuilds."""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..geometry import DrumGeometry

SHELL, CAP0, CAP1, LIFTER0 = 0, 1, 2, 3


def shell_facet_deviation_m(radius_m: float, max_edge_m: float) -> float:
    """Largest gap between a chord facet of length <= max_edge_m and its circle: R (1 - cos(pi/n))."""
    n = math.ceil(2 * math.pi * radius_m / max_edge_m)
    return radius_m * (1 - math.cos(math.pi / n))


def _lifter_buffers(w: SimpleNamespace, kl: int) -> None:
    """The lifter-face buffers of a wall-search workspace for kl candidates, with their views."""
    e = np.empty
    w.pxz, w.seg, w.q, w.tt = e((2, 3, kl)), e((5, 3, kl)), e((5, 3, kl)), e((2, 3, kl))
    w.seg01, w.seg23, w.seg4 = w.seg[0:2], w.seg[2:4], w.seg[4]
    w.tt0, w.tt1 = w.tt
    w.q0, w.q1, w.q2, w.q3, w.q4 = w.q
    w.q12, w.q34 = w.q[1:3], w.q[3:5]
    w.qflat = w.q.reshape(5, 3 * kl)
    w.slot = np.arange(kl)


@dataclass
class WallContacts:
    """Particle-wall contacts of one step, one row each (SI)."""
    pid: np.ndarray        # particle index
    elem: np.ndarray       # surface id (SHELL, CAP0, CAP1, LIFTER0 + k)
    delta: np.ndarray      # overlap (m), > 0
    en: np.ndarray         # (M, 3) unit normal from the wall into the particle
    point: np.ndarray      # (M, 3) contact point on the wall surface
    v_wall: np.ndarray     # (M, 3) wall velocity at the contact point
    key: np.ndarray | None = None   # pid * n_elem + elem (the engine's contact-state key)

    @property
    def n(self) -> int:
        return len(self.pid)


def wall_velocity(points: np.ndarray, omega_rad_s: float) -> np.ndarray:
    """Velocity (m/s) of drum points for the rotation -omega y_hat: (-omega z, 0, omega x)."""
    v = np.zeros_like(points)
    v[:, 0] = -omega_rad_s * points[:, 2]
    v[:, 2] = omega_rad_s * points[:, 0]
    return v


class AnalyticDrum:
    """Contact detection against the analytic drum at a given rotation angle."""

    def __init__(self, geom: DrumGeometry):
        self.g = geom
        self.n_elem = LIFTER0 + geom.n_lifters
        self.has_lifters = geom.n_lifters > 0 and geom.lifter_height_m > 0
        # radius inside which no lifter can be touched by a particle of radius r: r_top - r
        self.r_top = geom.base_distance_m - geom.lifter_height_m
        loc = geom.lifter_local()                                  # (4, 2) radial, tangential
        self._loc_r, self._loc_s = loc[:, 0], loc[:, 1]
        self._ang = geom.lifter_angles()
        self.n_near = geom.n_lifters
        self._seg_rot, self._seg = None, np.empty((5, 3, geom.n_lifters))
        # lifter_segments' constants, one per corner and lifter: the angle, (r, s) of the corner
        nl = geom.n_lifters
        self._ang4 = np.ascontiguousarray(np.broadcast_to(self._ang, (4, nl)))
        self._lrs = np.ascontiguousarray(np.broadcast_to(np.stack([self._loc_r, self._loc_s])[:, :, None], (2, 4, nl)))
        self._batch_rot, self._batch_seg, self._batch_next = np.zeros(0), None, 0
        self.set_max_radius(None)

    def set_max_radius(self, r_max_m: float | None) -> None:
        """Restrict the lifter search for particles of radius <= r_max_m: to the nearest lifter in angle if
        the free gap between lifters exceeds 4 r_max, to the two around the particle if it exceeds 2 r_max."""
        g = self.g
        if r_max_m is None or not self.has_lifters or g.n_lifters < 3:
            self.n_near = g.n_lifters
            return
        gap = 2 * self.r_top * math.sin(math.pi / g.n_lifters) - g.base_width_m
        # a particle can only reach the lifter nearest to it in angle when two of the largest particles
        # fit side by side between neighbouring lifters; else the two around it; else search all
        self.n_near = 1 if gap > 4 * r_max_m + 1e-9 else 2 if gap > 2 * r_max_m + 1e-9 else g.n_lifters

    def lifter_polygons(self, rotation_rad: float) -> np.ndarray:
        """Same corners as DrumGeometry.lifter_polygons (vectorised), shape (N, 4, 2)."""
        th = self._ang + rotation_rad
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        return np.stack([self._loc_r * c - self._loc_s * s, self._loc_r * s + self._loc_s * c], axis=-1)

    def candidates(self, x: np.ndarray, radius: np.ndarray, margin_m: float) -> np.ndarray:
        """Indices of particles within margin_m of some drum surface (rotation-invariant test)."""
        g = self.g
        rho = np.hypot(x[:, 0], x[:, 2])
        r_in = min(g.radius_m, self.r_top) if self.has_lifters else g.radius_m
        near = (rho + radius > r_in - margin_m) | (x[:, 1] - radius < margin_m) | \
            (g.length_m - x[:, 1] - radius < margin_m)
        return np.nonzero(near)[0]

    def lifter_segments(self, rotation_rad: float) -> np.ndarray:
        """The touchable faces of every lifter at rotation_rad, (5, 3, N): for faces 0-1, 1-2, 2-3 of
        lifter_polygons, the start corner (x, z), the edge vector (x, z) and its squared length.
        One buffer, kept while the rotation stays the same (the drum stands still while the bed
        settles) and overwritten by a call at another rotation; rotations given to
        prepare_segments() before come from its tables (the same numbers)."""
        if self._seg_rot != rotation_rad:
            k = self._batch_next
            if k < len(self._batch_rot) and self._batch_rot[k] == rotation_rad:
                self._seg = self._batch_seg[k]
                self._batch_next = k + 1
            else:
                self._seg = self._segments(np.array([rotation_rad]))[0]
            self._seg_rot = rotation_rad
        return self._seg

    def prepare_segments(self, rotations: np.ndarray) -> None:
        """Compute lifter_segments' tables for these rotations (the drum's next ones, in order) at once."""
        self._batch_rot = np.asarray(rotations, float)
        self._batch_seg = self._segments(self._batch_rot)
        self._batch_next = 0

    def _segments(self, rotations: np.ndarray) -> np.ndarray:
        """lifter_segments' table for each rotation, (K, 5, 3, N); every element as the rotation alone
        would give it."""
        K, nl = len(rotations), self.g.n_lifters
        cs = np.empty((3, K, 4, nl))                       # cos, sin, cos of each corner's lifter angle
        th = self._ang4 + rotations[:, None, None]
        np.cos(th, out=cs[0])
        np.sin(th, out=cs[1])
        cs[2] = cs[0]
        lrs = self._lrs[:, None]
        p = lrs * cs[0:2]                                  # r cos, s sin
        q = lrs * cs[1:3]                                  # r sin, s cos
        corners = np.empty((K, 2, 4, nl))                  # x and z of lifter_polygons
        np.subtract(p[0], p[1], out=corners[:, 0])
        np.add(q[0], q[1], out=corners[:, 1])
        seg = np.empty((K, 5, 3, nl))
        seg[:, :2] = corners[:, :, :3]
        np.subtract(corners[:, :, 1:], corners[:, :, :3], out=seg[:, 2:4])
        sq = seg[:, 2:4] * seg[:, 2:4]
        np.add(sq[:, 0], sq[:, 1], out=seg[:, 4])
        return seg

    def candidate_set(self, subset: np.ndarray | None, radius: np.ndarray) -> "CandidateSet":
        """What contact_rows needs about particles `subset` (indices into the full arrays; None: all)."""
        return CandidateSet(self, subset, radius)

    def contacts(self, x: np.ndarray, radius: np.ndarray, rotation_rad: float,
                 omega_rad_s: float, subset: np.ndarray | None = None) -> WallContacts:
        """Contacts of all particles (or of particles `subset` only; pid refers to the full arrays),
        sorted by (pid, elem)."""
        r = self.contact_rows(self.candidate_set(subset, radius), np.asarray(x, float).T, rotation_rad,
                              omega_rad_s)
        return WallContacts(r.key // self.n_elem, r.key % self.n_elem, r.delta, r.en.T, r.point.T, r.v_wall.T,
                            r.key)

    def contact_rows(self, cs: "CandidateSet", xt: np.ndarray, rotation_rad: float,
                     omega_rad_s: float) -> "WallRows":
        """Contacts of the particles of candidate set cs, positions xt (3, n) of all particles
        (component-major), sorted by key pid * n_elem + elem.

        Every candidate is tested against every surface it can reach at once: a (candidates, surfaces)
        table of overlaps (columns: shell, cap y = 0, cap y = L, then the nearest lifter(s) in angle,
        in ascending lifter id) and one of the normal and contact point each would have; the contacts
        are read off where the overlap is positive.  Per lifter only the nearest of its faces counts
        (the distance to the prism is the distance to its nearest face)."""
        g = self.g
        R, L = g.radius_m, g.length_m
        xs = xt if cs.pid is None else xt.take(cs.pid, axis=1)
        px, py, pz = xs[0], xs[1], xs[2]
        radius = cs.radius
        rho = np.hypot(px, pz)
        D, G = cs.overlap, cs.geom                 # (c, K) overlaps, (6, c, K) normal and point
        # shell: overlap r - (R - rho), normal towards the axis, point on the circle
        D[:, SHELL] = radius + rho - R
        rs = np.maximum(rho, 1e-300)               # (a particle on the axis cannot touch the shell)
        ux, uz = px / rs, pz / rs
        G[0, :, SHELL] = -ux
        G[2, :, SHELL] = -uz
        G[3, :, SHELL] = R * ux
        G[4, :, SHELL] = py
        G[5, :, SHELL] = R * uz
        # end caps: normals +y and -y (fixed in cs), the point below the centre
        D[:, CAP0] = radius - py
        D[:, CAP1] = radius - (L - py)
        G[3, :, CAP0:CAP1 + 1] = px[:, None]
        G[5, :, CAP0:CAP1 + 1] = pz[:, None]
        key = cs.key0
        # lifters: two sides and the top of each trapezoid (segments 0-1, 1-2, 2-3 of lifter_polygons);
        # only the lifters nearest in angle can be reached (see self.n_near)
        if self.has_lifters:
            nl, nn = g.n_lifters, cs.n_near
            if nn < nl:
                u = (np.arctan2(pz, px) - rotation_rad) / (2 * math.pi / nl)
                if nn == 1:
                    lif = np.mod(np.rint(u).astype(int), nl)[None, :]
                else:   # the two around the particle, in ascending id (keys stay sorted)
                    lif = np.sort(np.mod(np.floor(u).astype(int)[None, :] + np.arange(2)[:, None], nl), axis=0)
            else:
                lif = cs.all_lifters
            seg = self.lifter_segments(rotation_rad).take(lif, axis=2)        # (5, 3 faces, nn, c)
            ax, az, abx, abz = seg[0], seg[1], seg[2], seg[3]
            t = (px - ax) * abx
            t += (pz - az) * abz
            t /= seg[4]
            np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
            cx, cz = ax + t * abx, az + t * abz        # nearest point of each face
            dx, dz = px - cx, pz - cz
            dist = np.hypot(dx, dz)
            # nearest face of each lifter (the first of equals, as argmin), as a flat index into dist
            d0, d1, d2 = dist[0], dist[1], dist[2]
            face = (d1 < d0).astype(np.intp)
            face[d2 < np.minimum(d0, d1)] = 2
            near = cs.face_stride * face + cs.lifter_slot
            dm = dist.take(near)                       # (nn, c)
            D[:, LIFTER0:] = (radius - dm).T
            G[0, :, LIFTER0:] = (dx.take(near) / dm).T
            G[2, :, LIFTER0:] = (dz.take(near) / dm).T
            G[3, :, LIFTER0:] = cx.take(near).T
            G[4, :, LIFTER0:] = py[:, None]
            G[5, :, LIFTER0:] = cz.take(near).T
            key = key.copy()
            key[:, LIFTER0:] += lif.T
        hit = (D > 0).ravel().nonzero()[0]             # row-major: ascending pid, then ascending elem
        rows = G.reshape(6, -1).take(hit, axis=1)
        point = rows[3:]
        v_wall = np.empty_like(point)
        np.multiply(point[2], -omega_rad_s, out=v_wall[0])
        v_wall[1] = 0.0
        np.multiply(point[0], omega_rad_s, out=v_wall[2])
        k = key.take(hit)
        return WallRows(k, k // self.n_elem, D.take(hit), rows[:3], point, v_wall)


    # ------------------------------------------------------------------ per-surface candidate lists
    def lifter_reach_m(self) -> float:
        """Largest distance of a lifter corner from the axis: a rotation by d rad moves no lifter point
        farther than this times |d|."""
        return float(np.hypot(self._loc_r, self._loc_s).max()) if self.has_lifters else 0.0

    def lifter_face_distance(self, px: np.ndarray, pz: np.ndarray, seg: np.ndarray) -> np.ndarray:
        """Distance in the x-z plane from points (px, pz) to each face of seg ((5, 3, ...) face table
        broadcast against the points, as :meth:`lifter_segments` gives it): (3, ...)."""
        t = (px - seg[0]) * seg[2]
        t += (pz - seg[1]) * seg[3]
        t /= seg[4]
        np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
        return np.hypot(px - (seg[0] + t * seg[2]), pz - (seg[1] + t * seg[3]))

    def surface_candidates(self, x: np.ndarray, radius: np.ndarray, margin_m: float,
                           lifter_margin_m: float, rotation_rad: float) -> "SurfaceCandidates":
        """The particles (positions x (n, 3), radii) that may touch each surface while they stay within
        margin_m of x: the shell and end caps (rotation-invariant), and the (particle, lifter) pairs of
        :meth:`lifter_candidates`."""
        g = self.g
        rho = np.hypot(x[:, 0], x[:, 2])
        shell = np.nonzero(radius + rho - g.radius_m > -margin_m)[0]
        cap0 = np.nonzero(radius - x[:, 1] > -margin_m)[0]
        cap1 = np.nonzero(radius - (g.length_m - x[:, 1]) > -margin_m)[0]
        cap = np.concatenate([cap0, cap1])
        side = np.arange(len(cap)) >= len(cap0)             # True: the cap y = L
        key = cap * self.n_elem + np.where(side, CAP1, CAP0)
        o = np.argsort(key)
        cap, side, key = cap[o], side[o], key[o]
        sc = SurfaceCandidates(
            cap_fi=np.stack([cap, 2 * len(x) + cap]),
            shell_pid=shell, shell_r=radius[shell], shell_key=shell * self.n_elem + SHELL,
            cap_pid=cap, cap_r=radius[cap], cap_side=side, cap_key=key,
            cap_ny=np.where(side, -1.0, 1.0), cap_sgn=np.where(side, -1.0, 1.0), cap_off=np.where(side, g.length_m, 0.0))
        self.lifter_candidates(sc, x, radius, margin_m + lifter_margin_m, rotation_rad)
        return sc

    def lifter_candidates(self, sc: "SurfaceCandidates", x: np.ndarray, radius: np.ndarray, margin_m: float,
                          rotation_rad: float) -> None:
        """Set sc's (particle, lifter) pairs: every lifter, at rotation_rad, closer to a particle's
        centre x (n, 3) than its radius + margin_m (in ascending particle, then lifter id)."""
        sc.lifter_rotation = rotation_rad
        sc.lif_pid = sc.lif_id = sc.lif_key = np.zeros(0, np.intp)
        sc.lif_fi = np.zeros((2, 3, 0), np.intp)
        sc.lif_r = np.zeros(0)
        if not self.has_lifters:
            return
        rho = np.hypot(x[:, 0], x[:, 2])
        near = np.nonzero(rho + radius > self.r_top - margin_m)[0]
        if not len(near):
            return
        nl = self.g.n_lifters
        seg = self.lifter_segments(rotation_rad)                          # (5, 3 faces, N)
        # lifters a particle may reach: within beta of it in angle (the lifter's angular half-width and
        # the angle its reach subtends at the lifter's innermost radius)
        reach = float(radius[near].max()) + margin_m
        beta = math.atan2(max(abs(self._loc_s).max(), 0.0), self.r_top) + math.asin(min(1.0, reach / self.r_top))
        u = (np.arctan2(x[near, 2], x[near, 0]) - rotation_rad) / (2 * math.pi / nl)
        if beta < math.pi / nl - 1e-9:                                    # the nearest lifter in angle
            cand = np.mod(np.rint(u).astype(np.intp), nl)[None, :]
        elif beta < 2 * math.pi / nl - 1e-9:                              # the two around the particle
            cand = np.sort(np.mod(np.floor(u).astype(np.intp)[None, :] + np.arange(2)[:, None], nl), axis=0)
        else:
            cand = np.broadcast_to(np.arange(nl)[:, None], (nl, len(near)))
        dist = self.lifter_face_distance(x[near, 0], x[near, 2], seg.take(cand, axis=2)).min(axis=0)   # (c, k)
        hit = (radius[near] - dist > -margin_m).T                         # (k, c): particle, then lifter slot
        k, slot = np.nonzero(hit)
        lif = cand[slot, k]
        pid = near[k]
        sc.lif_pid, sc.lif_id, sc.lif_r = pid, lif, radius[pid]
        sc.lif_key = pid * self.n_elem + LIFTER0 + lif
        sc.lif_fi = np.repeat(np.stack([pid, 2 * len(x) + pid])[:, None, :], 3, axis=1)

    def refine(self, sc: "SurfaceCandidates", xt: np.ndarray, margin_m: float, lifter_margin_m: float,
               rotation_rad: float) -> "SurfaceCandidates":
        """The candidates of sc that may touch their surface while they stay within margin_m of the
        positions xt (3, n) (and, for the lifter pairs, while the drum's rotation stays within
        lifter_margin_m / lifter_reach_m() of rotation_rad): a subset of sc, in the same order."""
        g = self.g
        out = SurfaceCandidates(*(np.zeros(0, a.dtype) for a in (sc.shell_pid, sc.shell_r, sc.shell_key, sc.cap_pid,
                                                                 sc.cap_r, sc.cap_side, sc.cap_key, sc.cap_ny,
                                                                 sc.cap_sgn, sc.cap_off)))
        if len(sc.shell_pid):
            xs = xt.take(sc.shell_pid, axis=1)
            k = (sc.shell_r + np.hypot(xs[0], xs[2]) - g.radius_m > -margin_m).nonzero()[0]
            out.shell_pid, out.shell_r, out.shell_key = sc.shell_pid[k], sc.shell_r[k], sc.shell_key[k]
        if len(sc.cap_pid):
            y = xt[1].take(sc.cap_pid)
            k = (sc.cap_r - (y * sc.cap_sgn + sc.cap_off) > -margin_m).nonzero()[0]
            for f in ("cap_pid", "cap_r", "cap_side", "cap_key", "cap_ny", "cap_sgn", "cap_off"):
                setattr(out, f, getattr(sc, f)[k])
            out.cap_fi = sc.cap_fi[:, k]
        out.lifter_rotation = rotation_rad
        out.lif_pid, out.lif_id, out.lif_key, out.lif_r = sc.lif_pid, sc.lif_id, sc.lif_key, sc.lif_r
        out.lif_fi = sc.lif_fi
        if len(sc.lif_pid):
            pxz = xt.take(sc.lif_fi[:, 0])
            seg = self.lifter_segments(rotation_rad).take(sc.lif_id, axis=2)
            dist = self.lifter_face_distance(pxz[0], pxz[1], seg).min(axis=0)
            k = (sc.lif_r - dist > -(margin_m + lifter_margin_m)).nonzero()[0]
            out.lif_pid, out.lif_id, out.lif_key, out.lif_r = sc.lif_pid[k], sc.lif_id[k], sc.lif_key[k], sc.lif_r[k]
            out.lif_fi = sc.lif_fi[:, :, k]
        return out

    def touching(self, sc: "SurfaceCandidates", xt: np.ndarray, rotation_rad: float):
        """Contacts now among the candidates sc, positions xt (3, n) of all particles (C-contiguous):
        (key, rows), key pid * n_elem + elem ascending, rows (6, M): overlap, unit normal from the wall
        into the particle (x, y, z) and the contact point's x and z.  Each surface's overlap, normal
        and point are computed with the operations of :meth:`contact_rows`, so both give the same
        numbers.  They are computed for every candidate into one table (sc's workspace: shell, cap,
        lifter columns; its constant rows set once per candidate set) and the touching columns are
        read off it in key order."""
        add, sub, mul, div = np.add, np.subtract, np.multiply, np.divide
        g = self.g
        w = sc.workspace()
        T = w.T
        if w.ks:                       # shell: overlap r - (R - rho), normal towards the axis, point on the circle
            xt.take(sc.shell_pid, axis=1, out=w.xs, mode="clip")
            rho = np.hypot(w.xs0, w.xs2, w.rho)
            ds = add(sc.shell_r, rho, w.s_d)
            sub(ds, g.radius_m, ds)
            rs = np.maximum(rho, 1e-300, out=w.rs)     # (a particle on the axis cannot touch the shell)
            ux = div(w.xs0, rs, w.ux)
            uz = div(w.xs2, rs, w.uz)
            np.negative(ux, w.s_nx)
            np.negative(uz, w.s_nz)
            mul(ux, g.radius_m, w.s_px)
            mul(uz, g.radius_m, w.s_pz)
        if w.kc:                       # end caps: normals +y (y = 0) and -y (y = L), the point below the centre
            xt.take(sc.cap_fi, out=w.c_pxz, mode="clip")
            q = mul(xt[1].take(sc.cap_pid), sc.cap_sgn, w.qc)   # y, or L - y as -y + L
            add(q, sc.cap_off, q)
            sub(sc.cap_r, q, w.c_d)
        if w.kl:                       # lifters: the nearest of the two sides and the top of each candidate lifter
            k = w.kl
            pxz, seg, q, tt = w.pxz, w.seg, w.q, w.tt
            xt.take(sc.lif_fi, out=pxz, mode="clip")   # (2, 3 faces, k): the particle's x and z
            self.lifter_segments(rotation_rad).take(sc.lif_id, axis=2, out=seg, mode="clip")   # (5, 3 faces, k)
            sub(pxz, w.seg01, tt)                      # q: distance, dx, dz, nearest point x, z of each face
            mul(tt, w.seg23, tt)
            c, t = w.q34, w.q3
            add(w.tt0, w.tt1, t)
            div(t, w.seg4, t)
            np.maximum(t, 0.0, out=t)
            np.minimum(t, 1.0, out=t)
            w.q4[...] = t
            mul(c, w.seg23, c)
            add(c, w.seg01, c)
            sub(pxz, c, w.q12)
            np.hypot(w.q1, w.q2, w.q0)
            near = w.q0.argmin(axis=0)                 # the first of equal distances
            mul(near, k, near)
            add(near, w.slot, near)
            qn = w.qflat.take(near, axis=1)            # (5, k) of each lifter's nearest face
            sub(sc.lif_r, qn[0], w.l_d)
            div(qn[1], qn[0], w.l_nx)
            div(qn[2], qn[0], w.l_nz)
            w.l_p[...] = qn[3:5]
        hit = np.greater(w.T0, 0.0, w.hit).nonzero()[0]
        key = w.key.take(hit)
        order = key.argsort()
        return key.take(order), T.take(hit.take(order), axis=1)


@dataclass
class WallRows:
    """Particle-wall contacts of one step in the integrator's component-major layout (SI)."""
    key: np.ndarray        # pid * n_elem + elem, ascending
    pid: np.ndarray        # particle index
    delta: np.ndarray      # overlap (m), > 0
    en: np.ndarray         # (3, M) unit normal from the wall into the particle
    point: np.ndarray      # (3, M) contact point on the wall surface
    v_wall: np.ndarray     # (3, M) wall velocity at the contact point


class CandidateSet:
    """The particles a drum's contact search looks at (the wall candidates of one neighbour-list build)
    and the work tables of :meth:`AnalyticDrum.contact_rows` for them, with their constant entries."""

    def __init__(self, drum: AnalyticDrum, subset: np.ndarray | None, radius: np.ndarray):
        self.pid = None if subset is None else np.asarray(subset, np.intp)
        self.radius = np.asarray(radius, float) if subset is None else np.asarray(radius, float)[self.pid]
        c = len(self.radius)
        nl = drum.g.n_lifters if drum.has_lifters else 0
        self.n_near = nn = min(drum.n_near, nl)
        n_col = LIFTER0 + nn
        self.overlap = np.empty((c, n_col))
        geom = np.zeros((6, c, n_col))                 # normal (x, y, z), contact point (x, y, z)
        geom[1, :, CAP0] = 1.0
        geom[1, :, CAP1] = -1.0
        geom[4, :, CAP1] = drum.g.length_m
        self.geom = geom
        ids = np.arange(c) if self.pid is None else self.pid
        self.key0 = ids[:, None] * drum.n_elem + np.minimum(np.arange(n_col), LIFTER0)[None, :]
        self.all_lifters = np.broadcast_to(np.arange(nl)[:, None], (nl, c))
        # flat index into a (3 faces, nn, c) table: face * face_stride + lifter_slot
        self.face_stride = nn * c
        self.lifter_slot = np.arange(nn * c).reshape(nn, c)


@dataclass
class SurfaceCandidates:
    """The candidates of :meth:`AnalyticDrum.touching`: per surface, the particles (and for the
    lifters the (particle, lifter) pairs) that can touch it, their radii and contact-state keys
    (particle * n_elem + surface)."""
    shell_pid: np.ndarray
    shell_r: np.ndarray
    shell_key: np.ndarray
    cap_pid: np.ndarray
    cap_r: np.ndarray
    cap_side: np.ndarray       # True: the cap y = L
    cap_key: np.ndarray
    cap_ny: np.ndarray         # the normal's y component (+1 at y = 0, -1 at y = L)
    cap_sgn: np.ndarray        # the distance from the cap is cap_sgn * y + cap_off
    cap_off: np.ndarray
    lif_pid: np.ndarray = None
    lif_id: np.ndarray = None
    lif_r: np.ndarray = None
    lif_key: np.ndarray = None
    lif_fi: np.ndarray = None     # (2, 3, k) flat indices of the pairs' particles' x and z into (3, n) positions
    cap_fi: np.ndarray = None     # (2, k) flat indices of the cap candidates' x and z into (3, n) positions
    lifter_rotation: float = 0.0   # drum rotation (rad) at which the lifter pairs were found
    _slot: np.ndarray = None
    _ws: SimpleNamespace = None

    @property
    def n_max(self) -> int:
        """Upper bound of the contacts of one step."""
        return len(self.shell_pid) + len(self.cap_pid) + len(self.lif_pid)

    def slot(self, k: int) -> np.ndarray:
        """arange(k), kept."""
        if self._slot is None or len(self._slot) != k:
            self._slot = np.arange(k)
        return self._slot

    def workspace(self) -> SimpleNamespace:
        """The arrays AnalyticDrum.touching uses for these candidates, and their views (made once):
        T (6, shell + cap + lifter candidates) with rows overlap, normal (x, y, z), point (x, z), its
        constant entries set; the candidates' keys in T's column order."""
        w = self._ws
        ks, kc, kl = len(self.shell_pid), len(self.cap_pid), len(self.lif_pid)
        if w is not None and (w.ks, w.kc, w.kl) == (ks, kc, kl):
            return w
        e = np.empty
        w = self._ws = SimpleNamespace(ks=ks, kc=kc, kl=kl)
        a, b = ks, ks + kc
        w.T = T = np.zeros((6, b + kl))
        w.T0 = T[0]
        T[2, a:b] = self.cap_ny
        w.key = np.concatenate([self.shell_key, self.cap_key, self.lif_key]).astype(np.intp)
        w.hit = e(b + kl, bool)
        w.xs, w.rho, w.rs, w.ux, w.uz = e((3, ks)), e(ks), e(ks), e(ks), e(ks)
        w.xs0, w.xs2 = w.xs[0], w.xs[2]
        w.s_d, w.s_nx, w.s_nz, w.s_px, w.s_pz = T[0, :a], T[1, :a], T[3, :a], T[4, :a], T[5, :a]
        w.c_d, w.c_pxz, w.qc = T[0, a:b], T[4:6, a:b], e(kc)
        _lifter_buffers(w, kl)
        w.l_d, w.l_nx, w.l_nz, w.l_p = T[0, b:], T[1, b:], T[3, b:], T[4:6, b:]
        return w
        e = np.empty
        w = self._ws = SimpleNamespace(ks=ks, kc=kc, kl=kl)
        w.xs, w.rho, w.ds, w.hs = e((3, ks)), e(ks), e(ks), e(ks, bool)
        w.xs0, w.xs2 = w.xs[0], w.xs[2]
        w.xc, w.qc, w.dc, w.hc = e((3, kc)), e(kc), e(kc), e(kc, bool)
        w.xc0, w.xc1, w.xc2 = w.xc
        _lifter_buffers(w, kl)
        w.dl, w.hl = e(kl), e(kl, bool)
        return w
