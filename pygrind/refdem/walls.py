"""Analytic drum for the reference DEM: the exact shapes the STL mesh approximates (§3.1, Fig. 3.1).

Surfaces (element ids): 0 the shell, a circle of radius R about the y axis; 1 the end cap y = 0;
2 the end cap y = L; 3 + k lifter k, an isosceles trapezoid prism along y (its two sides and its top;
the base chord lies inside the shell and is never touched).  Corners come from
:meth:`pygrind.geometry.DrumGeometry.lifter_polygons` at the current drum rotation.

Neglected against the LIGGGHTS mesh (:func:`pygrind.engine.mesh.drum_mesh`): the mesh shell is a polygon
with vertices on the circle, so its facets sit up to R (1 - cos(pi/n)) inside the circle for an arc of n
facets per turn (:func:`shell_facet_deviation_m`; 0.08 mm for the 8 mm edges of the base case, about 3 %
of the smallest rock's radius); the analytic shell has no facet edges.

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


def _segment_closest(px, pz, a, b):
    """Closest points of segments a->b (K, 2) to points (n,) x (n,): returns cx, cz, dist (n, K)."""
    ab = b - a                                      # (K, 2)
    L2 = np.einsum("kj,kj->k", ab, ab)
    t = ((px[:, None] - a[None, :, 0]) * ab[None, :, 0] + (pz[:, None] - a[None, :, 1]) * ab[None, :, 1]) / L2
    t = np.clip(t, 0.0, 1.0)
    cx = a[None, :, 0] + t * ab[None, :, 0]
    cz = a[None, :, 1] + t * ab[None, :, 1]
    return cx, cz, np.hypot(px[:, None] - cx, pz[:, None] - cz)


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

    def lifter_polygons(self, rotation_rad: float) -> np.ndarray:
        """Same corners as DrumGeometry.lifter_polygons (vectorised), shape (N, 4, 2)."""
        th = self._ang + rotation_rad
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        return np.stack([self._loc_r * c - self._loc_s * s, self._loc_r * s + self._loc_s * c], axis=-1)

    def contacts(self, x: np.ndarray, radius: np.ndarray, rotation_rad: float,
                 omega_rad_s: float) -> WallContacts:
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
            pid.append(i); elem.append(np.full(len(i), SHELL)); delta.append(d[i])
            en.append(np.c_[-ux, np.zeros(len(i)), -uz])
            pt.append(np.c_[R * ux, py[i], R * uz])
        # end caps
        for e, dd, ny, yw in ((CAP0, radius - py, 1.0, 0.0), (CAP1, radius - (L - py), -1.0, L)):
            i = np.nonzero(dd > 0)[0]
            if len(i):
                pid.append(i); elem.append(np.full(len(i), e)); delta.append(dd[i])
                en.append(np.tile([0.0, ny, 0.0], (len(i), 1)))
                pt.append(np.c_[px[i], np.full(len(i), yw), pz[i]])
        # lifters: two sides and the top of each trapezoid (segments 0-1, 1-2, 2-3 of lifter_polygons)
        if self.has_lifters:
            cand = np.nonzero(rho + radius > self.r_top)[0]
            if len(cand):
                poly = self.lifter_polygons(rotation_rad)         # (N, 4, 2)
                a = poly[:, :3, :].reshape(-1, 2)
                b = poly[:, 1:, :].reshape(-1, 2)
                cx, cz, dist = _segment_closest(px[cand], pz[cand], a, b)
                nl = g.n_lifters
                dist = dist.reshape(len(cand), nl, 3)
                k = np.argmin(dist, axis=2)                        # nearest face of each lifter
                dmin = np.take_along_axis(dist, k[..., None], 2)[..., 0]
                ov = radius[cand][:, None] - dmin
                ci, li = np.nonzero(ov > 0)
                if len(ci):
                    flat = li * 3 + k[ci, li]
                    qx, qz = cx[ci, flat], cz[ci, flat]
                    p = cand[ci]
                    dm = dmin[ci, li]
                    nx, nz = (px[p] - qx) / dm, (pz[p] - qz) / dm
                    pid.append(p); elem.append(LIFTER0 + li); delta.append(ov[ci, li])
                    en.append(np.c_[nx, np.zeros(len(p)), nz])
                    pt.append(np.c_[qx, py[p], qz])
        if not pid:
            z = np.zeros((0, 3))
            return WallContacts(np.zeros(0, int), np.zeros(0, int), np.zeros(0), z, z, z)
        point = np.vstack(pt)
        return WallContacts(np.concatenate(pid), np.concatenate(elem).astype(int), np.concatenate(delta),
                            np.vstack(en), point, wall_velocity(point, omega_rad_s))
