"""Drum-and-lifter geometry (§3.1, Fig. 3.1), shared by the STL mesh and the reference DEM.

Coordinates (SI, metres): the drum axis is the y axis (gravity is -z), the drum spans
y in [0, L]; the cross-section lies in the x-z plane with the axis at x = z = 0.
Lifter i is centred at angle theta_i = 2 pi i / N (measured from +x towards +z) at t = 0.

Each lifter is an isosceles trapezoid:
* base corners on the shell circle at theta_i +- half_angle (1.8 deg), base width w_b = 2 R sin(half_angle);
* top parallel to the base chord at a distance h (lifter height) inward, width w_t = top_ratio * w_b (0.8).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import MillConfig

#: gravitational acceleration of every deck and of the reference DEM (m/s², -z)
GRAVITY_M_S2 = (0.0, 0.0, -9.81)
#: rotation axis of the drum (and of its walls in the decks: fix move/mesh, surface_ang_vel): -y, so
#: that a positive speed turns the charge up on the +x side
DRUM_AXIS = (0.0, -1.0, 0.0)
DRUM_AXIS_DECK = " ".join(f"{c:.1f}" for c in DRUM_AXIS)   # as the decks write it: "0.0 -1.0 0.0"


@dataclass(frozen=True)
class DrumGeometry:
    radius_m: float
    length_m: float
    n_lifters: int
    lifter_height_m: float
    half_angle_rad: float
    top_ratio: float

    @classmethod
    def from_config(cls, cfg: MillConfig) -> "DrumGeometry":
        m = cfg.mill
        return cls(m.diameter_mm * 5e-4, m.length_mm * 1e-3, m.n_lifters, m.lifter_height_mm * 1e-3,
                   math.radians(m.lifter_half_angle_deg), m.lifter_top_ratio)

    @property
    def base_width_m(self) -> float:
        return 2 * self.radius_m * math.sin(self.half_angle_rad)

    @property
    def top_width_m(self) -> float:
        return self.top_ratio * self.base_width_m

    @property
    def base_distance_m(self) -> float:
        """Distance of the base chord from the axis."""
        return self.radius_m * math.cos(self.half_angle_rad)

    def lifter_angles(self) -> np.ndarray:
        return 2 * math.pi * np.arange(self.n_lifters) / max(self.n_lifters, 1)

    def lifter_local(self) -> np.ndarray:
        """Trapezoid corners in the lifter's own frame (radial r, tangential s), counter-clockwise.

        Order: base(-s), top(-s), top(+s), base(+s). Shape (4, 2).
        """
        rb, rt = self.base_distance_m, self.base_distance_m - self.lifter_height_m
        hb, ht = self.base_width_m / 2, self.top_width_m / 2
        return np.array([[rb, -hb], [rt, -ht], [rt, ht], [rb, hb]])

    def lifter_polygons(self, rotation_rad: float = 0.0) -> np.ndarray:
        """Corners of every lifter in the x-z plane, shape (N, 4, 2), drum rotated by rotation_rad."""
        loc = self.lifter_local()
        out = np.empty((self.n_lifters, 4, 2))
        for i, th in enumerate(self.lifter_angles() + rotation_rad):
            c, s = math.cos(th), math.sin(th)
            # radial unit (c, s), tangential unit (-s, c)
            out[i, :, 0] = loc[:, 0] * c - loc[:, 1] * s
            out[i, :, 1] = loc[:, 0] * s + loc[:, 1] * c
        return out

    def cross_section(self, max_edge_m: float) -> np.ndarray:
        """Closed boundary of the free cross-section (shell arcs + lifter profiles), counter-clockwise.

        Returns (M, 2) points with monotonically increasing polar angle (the region is star-shaped
        about the axis), each edge no longer than max_edge_m. The shell arcs' vertices lie on the circle.
        """
        R = self.radius_m
        if self.n_lifters == 0 or self.lifter_height_m <= 0:
            n = max(12, math.ceil(2 * math.pi * R / max_edge_m))
            a = 2 * math.pi * np.arange(n) / n
            return np.c_[R * np.cos(a), R * np.sin(a)]
        pts: list[np.ndarray] = []
        angles = self.lifter_angles()
        polys = self.lifter_polygons()
        for i in range(self.n_lifters):
            p = polys[i]
            # lifter i from base(-s) to base(+s), subdividing each edge
            for k in range(3):
                a, b = p[k], p[k + 1]
                n = max(1, math.ceil(np.linalg.norm(b - a) / max_edge_m))
                t = np.arange(n)[:, None] / n
                pts.append(a + t * (b - a))
            # shell arc from this lifter's +s base corner to the next lifter's -s base corner
            a0 = angles[i] + self.half_angle_rad
            a1 = angles[(i + 1) % self.n_lifters] - self.half_angle_rad + (2 * math.pi if i == self.n_lifters - 1 else 0)
            n = max(1, math.ceil(R * (a1 - a0) / max_edge_m))
            a = a0 + (a1 - a0) * np.arange(n) / n
            pts.append(np.c_[R * np.cos(a), R * np.sin(a)])
        out = np.vstack(pts)
        # start at the polygon point of smallest angle so the angle sequence increases monotonically
        ang = np.unwrap(np.arctan2(out[:, 1], out[:, 0]))
        return out[np.argsort(ang % (2 * math.pi), kind="stable")]

    def inner_clear_radius_m(self) -> float:
        """Radius of the largest axis-centred circle that touches no lifter."""
        if self.n_lifters == 0 or self.lifter_height_m <= 0:
            return self.radius_m
        rt = self.base_distance_m - self.lifter_height_m
        return float(rt)
