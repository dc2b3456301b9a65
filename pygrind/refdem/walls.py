"""Analytic drum for the reference DEM: the exact shapes the STL mesh approximates (§3.1, Fig. 3.1).

Surfaces (element ids): 0 the shell, a circle of radius R about the y axis; 1 the end cap y = 0;
2 the end cap y = L; 3 + k lifter k, an isosceles trapezoid prism along y (its two sides and its top;
the base chord lies inside the shell and is never touched).  Corners come from
:meth:`pygrind.geometry.DrumGeometry.lifter_polygons` at the current drum rotation.

Neglected against the LIGGGHTS mesh (:func:`pygrind.engine.mesh.drum_mesh`): the mesh shell is a polygon
with vertices on the circle, so the middle of each facet lies R (1 - cos(pi/n)) inside the circle, n the
facets per turn (:func:`shell_facet_deviation_m` of ``mill.diameter_mm / 2`` and ``mill.mesh_max_edge_mm``;
R = 100 mm: 0.08 mm for 8 mm edges, 0.68 mm for 24 mm edges).  The analytic shell is the circle itself:
it has no flats and no facet edges.  run.py records the value in summary.json (``shell_facet_deviation_m``)
so a cross-check can quote it.

The drum turns with angular velocity vector -omega y_hat (polar angles from +x towards +z grow), so a
wall point p has velocity (-omega p_z, 0, omega p_x); the end caps turn with the shell.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import DrumGeometry

SHELL, CAP0, CAP1, LIFTER0 = 0, 1, 2, 3


def shell_facet_deviation_m(radius_m: float, max_edge_m: float) -> float:
    """Largest gap between a chord facet of length <= max_edge_m and its circle: R (1 - cos(pi/n))."""
    n = math.ceil(2 * math.pi * radius_m / max_edge_m)
    return radius_m * (1 - math.cos(math.pi / n))


@dataclass
class WallContacts:
    """Particle-wall contacts of one step, one row each (SI)."""
    pid: np.ndarray        # particle index
    elem: np.ndarray       # surface id (SHELL, CAP0, CAP1, LIFTER0 + k)
    delta: np.ndarray      # overlap (m), > 0
    en: np.ndarray         # (M, 3) unit normal from the wall into the particle
    point: np.ndarray      # (M, 3) contact point on the wall surface
    v_wall: np.ndarray     # (M, 3) wall velocity at the contact point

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

    def contacts(self, x: np.ndarray, radius: np.ndarray, rotation_rad: float,
                 omega_rad_s: float, subset: np.ndarray | None = None) -> WallContacts:
        """Contacts of all particles (or of particles `subset` only; pid refers to the full arrays)."""
        if subset is not None:
            wc = self.contacts(x[subset], radius[subset], rotation_rad, omega_rad_s)
            wc.pid = subset[wc.pid]
            return wc
        g = self.g
        R, L = g.radius_m, g.length_m
        px, py, pz = x[:, 0], x[:, 1], x[:, 2]
        rho = np.hypot(px, pz)
        pid, elem, delta, en, pt = [], [], [], [], []

        # shell: overlap r - (R - rho)
        d = radius + rho - R
        i = np.nonzero(d > 0)[0]
        if len(i):
            ux, uz = px[i] / rho[i], pz[i] / rho[i]
            m = len(i)
            n_ = np.zeros((m, 3)); n_[:, 0] = -ux; n_[:, 2] = -uz
            q = np.empty((m, 3)); q[:, 0] = R * ux; q[:, 1] = py[i]; q[:, 2] = R * uz
            pid.append(i); elem.append(np.full(m, SHELL)); delta.append(d[i]); en.append(n_); pt.append(q)
        # end caps
        for e, dd, ny, yw in ((CAP0, radius - py, 1.0, 0.0), (CAP1, radius - (L - py), -1.0, L)):
            i = np.nonzero(dd > 0)[0]
            if len(i):
                m = len(i)
                n_ = np.zeros((m, 3)); n_[:, 1] = ny
                q = x[i].copy(); q[:, 1] = yw
                pid.append(i); elem.append(np.full(m, e)); delta.append(dd[i]); en.append(n_); pt.append(q)
        # lifters: two sides and the top of each trapezoid (segments 0-1, 1-2, 2-3 of lifter_polygons);
        # only the lifters nearest in angle can be reached (see self.n_near)
        if self.has_lifters:
            cand = np.nonzero(rho + radius > self.r_top)[0]
            if len(cand):
                poly = self.lifter_polygons(rotation_rad)         # (N, 4, 2)
                nl = g.n_lifters
                if self.n_near < nl:
                    theta = np.arctan2(pz[cand], px[cand]) - rotation_rad
                    u = theta / (2 * math.pi / nl)
                    if self.n_near == 1:
                        lif = np.mod(np.rint(u).astype(int), nl)[:, None]
                    else:
                        lif = np.mod(np.floor(u).astype(int)[:, None] + np.arange(2)[None, :], nl)
                else:
                    lif = np.broadcast_to(np.arange(nl), (len(cand), nl))
                pl = poly[lif]                                     # (c, nn, 4, 2)
                a, b = pl[:, :, :3, :], pl[:, :, 1:, :]
                abx, abz = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
                qx0 = px[cand][:, None, None] - a[..., 0]
                qz0 = pz[cand][:, None, None] - a[..., 1]
                t = np.clip((qx0 * abx + qz0 * abz) / (abx * abx + abz * abz), 0.0, 1.0)
                cx, cz = a[..., 0] + t * abx, a[..., 1] + t * abz
                dist = np.hypot(px[cand][:, None, None] - cx, pz[cand][:, None, None] - cz)
                kf = np.argmin(dist, axis=2)                       # nearest face of each lifter
                ci, li = np.nonzero(np.take_along_axis(dist, kf[..., None], 2)[..., 0] < radius[cand][:, None])
                if len(ci):
                    f = kf[ci, li]
                    qx, qz, dm = cx[ci, li, f], cz[ci, li, f], dist[ci, li, f]
                    p = cand[ci]
                    m = len(p)
                    n_ = np.zeros((m, 3)); n_[:, 0] = (px[p] - qx) / dm; n_[:, 2] = (pz[p] - qz) / dm
                    q = np.empty((m, 3)); q[:, 0] = qx; q[:, 1] = py[p]; q[:, 2] = qz
                    pid.append(p); elem.append(LIFTER0 + lif[ci, li]); delta.append(radius[p] - dm)
                    en.append(n_); pt.append(q)
        if not pid:
            z = np.zeros((0, 3))
            return WallContacts(np.zeros(0, int), np.zeros(0, int), np.zeros(0), z, z, z)
        point = np.vstack(pt)
        return WallContacts(np.concatenate(pid), np.concatenate(elem).astype(int), np.concatenate(delta),
                            np.vstack(en), point, wall_velocity(point, omega_rad_s))
