"""Drum-and-lifter triangle meshes (trimesh), written as ASCII STL for `fix mesh/surface`.

Built in the world frame (pygrind.geometry: drum axis y); the engine meshes a run folder gives
LIGGGHTS (`engine_meshes`: meshes/shell.stl, meshes/lifters.stl) are written in the engine frame
(pygrind.engine.frame, `write_engine_stl`), the viewing mesh meshes/drum.stl in the world frame.

`drum_mesh` is the closed boundary of the free space inside the mill: the shell with its lifters
(the cross-section of :mod:`pygrind.geometry` extruded along the axis y in [0, L]) and two end caps.
Edges are at most `mill.mesh_max_edge_mm` in the cross-section and caps and `mill.mesh_axial_edge_mm`
along the axis, and no angle is tiny, so LIGGGHTS accepts the mesh without `curvature_tolerant`
(see LIGGGHTS-NOTES: long thin strips are refused). Normals point into the free space (towards
the particles).
"""
from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import MillConfig
from ..fileio import atomic_write_text
from ..geometry import DrumGeometry
from .frame import to_engine

if TYPE_CHECKING:
    import trimesh


def _trimesh():
    """trimesh, imported where a mesh is built (0.6 s of import the extractor and CLI need not pay)."""
    import trimesh
    return trimesh


def _stitch(inner_idx: np.ndarray, inner_ang: np.ndarray, outer_idx: np.ndarray, outer_ang: np.ndarray):
    """Counter-clockwise triangles of the band between two closed rings sorted by increasing angle."""
    tris = []
    ni, no = len(inner_idx), len(outer_idx)
    i = j = 0
    ai = np.append(inner_ang, inner_ang[0] + 2 * math.pi)
    ao = np.append(outer_ang, outer_ang[0] + 2 * math.pi)
    while i < ni or j < no:
        if j >= no or (i < ni and ai[i + 1] <= ao[j + 1]):
            tris.append((inner_idx[i % ni], outer_idx[j % no], inner_idx[(i + 1) % ni]))
            i += 1
        else:
            tris.append((inner_idx[i % ni], outer_idx[j % no], outer_idx[(j + 1) % no]))
            j += 1
    return tris


def _stitch_open(lo: np.ndarray, hi: np.ndarray, ang_lo: np.ndarray, ang_hi: np.ndarray):
    """Counter-clockwise triangles between two open polylines (indices, sorted by angle) that share
    their end angles; `lo` is the inner polyline."""
    tris = []
    i = j = 0
    while i < len(lo) - 1 or j < len(hi) - 1:
        if j >= len(hi) - 1 or (i < len(lo) - 1 and ang_lo[i + 1] <= ang_hi[j + 1]):
            tris.append((lo[i], hi[j], lo[i + 1]))
            i += 1
        else:
            tris.append((lo[i], hi[j], hi[j + 1]))
            j += 1
    return tris


def _disk(boundary: np.ndarray, h: float, h_inner: float | None = None):
    """Triangulate a near-circular star-shaped polygon (angles increasing) with concentric rings.

    Returns (vertices_2d, triangles), boundary points first, counter-clockwise triangles.
    """
    h = max(h, h_inner or h)
    r_in = np.hypot(boundary[:, 0], boundary[:, 1]).min()
    ang_b = np.arctan2(boundary[:, 1], boundary[:, 0])
    a0 = ang_b[0]
    ang_b = a0 + np.mod(ang_b - a0, 2 * math.pi)
    verts = [boundary]
    n_r = max(1, math.ceil((r_in - 0.5 * h) / h))
    radii = np.linspace(r_in - 0.5 * h, h, n_r) if r_in > 1.5 * h else np.array([])
    offset = len(boundary)
    prev_idx, prev_ang = np.arange(len(boundary)), ang_b
    tris = []
    for r in radii:
        n = max(6, math.ceil(2 * math.pi * r / h))
        a = a0 + 2 * math.pi * (np.arange(n) + 0.5) / n
        idx = offset + np.arange(n)
        verts.append(np.c_[r * np.cos(a), r * np.sin(a)])
        tris += _stitch(idx, a, prev_idx, prev_ang)
        prev_idx, prev_ang = idx, a
        offset += n
    centre = offset
    verts.append(np.zeros((1, 2)))
    n = len(prev_idx)
    tris += [(centre, prev_idx[k], prev_idx[(k + 1) % n]) for k in range(n)]
    return np.vstack(verts), np.array(tris)


def _cap(g: DrumGeometry, sec: np.ndarray, h: float, h_cap: float | None = None):
    """End-cap triangulation matching the cross-section `sec` point for point.

    Between lifters: layered bands from the lifter tops out to the shell, one layer per lifter-side
    subdivision; inside the lifter tops: a concentric-ring disk. Returns (vertices_2d, triangles).
    """
    if g.n_lifters == 0 or g.lifter_height_m <= 0:
        return _disk(sec, h, h_cap)
    polys = g.lifter_polygons()
    R = g.radius_m
    n_side = max(1, math.ceil(np.linalg.norm(polys[0, 1] - polys[0, 0]) / h))
    verts: list[np.ndarray] = []
    tris: list[tuple] = []
    count = 0
    inner_ring: list[np.ndarray] = []

    def add(pts):
        nonlocal count
        verts.append(pts)
        idx = count + np.arange(len(pts))
        count += len(pts)
        return idx

    angles = g.lifter_angles()
    for i in range(g.n_lifters):
        k = (i + 1) % g.n_lifters
        p, q = polys[i], polys[k]
        layers, layer_ang = [], []
        for j in range(n_side + 1):
            left = p[2] + (j / n_side) * (p[3] - p[2])               # +s side of lifter i (top -> base)
            right = q[0] + ((n_side - j) / n_side) * (q[1] - q[0])   # -s side of lifter k (top -> base)
            al = math.atan2(left[1], left[0])
            ar = math.atan2(right[1], right[0])
            ar = al + (ar - al) % (2 * math.pi)
            if j == n_side:
                a0 = angles[i] + g.half_angle_rad
                a1 = angles[k] - g.half_angle_rad + (2 * math.pi if k == 0 else 0)
                n = max(1, math.ceil(R * (a1 - a0) / h))
                a = a0 + (a1 - a0) * np.arange(1, n) / n
                mid = np.c_[R * np.cos(a), R * np.sin(a)]
            else:
                r = 0.5 * (np.hypot(*left) + np.hypot(*right))
                n = max(1, math.ceil(r * (ar - al) / h))
                a = al + (ar - al) * np.arange(1, n) / n
                mid = np.c_[r * np.cos(a), r * np.sin(a)]
            pts = np.vstack([left, mid, right])
            idx = add(pts)
            layers.append(idx)
            ang = np.arctan2(pts[:, 1], pts[:, 0])
            layer_ang.append(al + np.mod(ang - al, 2 * math.pi))
            if j == 0:
                inner_ring.append(pts[:-1])  # top(+s) of lifter i and the layer-0 arc; top(-s) of k next
        for j in range(n_side):
            tris += _stitch_open(layers[j], layers[j + 1], layer_ang[j], layer_ang[j + 1])
    # the disk inside the lifter tops: boundary = [top(-s) of lifter i, then ring piece i] for every i
    ring = []
    for i in range(g.n_lifters):
        ring.append(polys[i][1][None, :])
        ring.append(inner_ring[i])
    ring = np.vstack(ring)
    ang = np.unwrap(np.arctan2(ring[:, 1], ring[:, 0]))
    ring = ring[np.argsort(np.mod(ang, 2 * math.pi), kind="stable")]
    dv, dt = _disk(ring, h, h_cap)
    base = count
    verts.append(dv)
    tris = np.vstack([np.array(tris), dt + base])
    return np.vstack(verts), tris


def _n_axial(cfg: MillConfig, g: DrumGeometry) -> int:
    return max(1, math.ceil(g.length_m / (cfg.mill.mesh_axial_edge_mm * 1e-3)))


def _closed_prism(section: np.ndarray, length: float, nz: int, cap2d: np.ndarray, cap_t: np.ndarray):
    """A cross-section extruded along y in [0, length] and closed by two caps, normals inward.

    `cap2d` must start with the section's points (the caps share them with the side)."""
    verts, faces = _extrude_polyline(section, length, nz, closed=True)
    vl, fl, nv = [verts], [faces], len(verts)
    for y, flip in ((0.0, False), (length, True)):
        vl.append(np.c_[cap2d[:, 0], np.full(len(cap2d), y), cap2d[:, 1]])
        fl.append((cap_t[:, ::-1] if flip else cap_t) + nv)
        nv += len(cap2d)
    # cap vertices that coincide with side vertices are merged here (same formulas, same points)
    mesh = _trimesh().Trimesh(np.vstack(vl), np.vstack(fl), process=True)
    mesh.remove_unreferenced_vertices()
    if not mesh.is_winding_consistent:
        raise RuntimeError("drum mesh: inconsistent triangle winding (bug in mesh construction)")
    # a closed surface with outward normals has positive volume; we want normals into the free space
    if mesh.volume > 0:
        mesh.invert()
    return mesh


def drum_mesh(cfg: MillConfig, geometry: DrumGeometry) -> trimesh.Trimesh:
    """Watertight drum with end caps and lifters; metres; normals into the free space (geometry: the
    condition's DrumGeometry, MillQuantities.geometry)."""
    g = geometry
    h = cfg.mill.mesh_max_edge_mm * 1e-3
    sec = g.cross_section(h)                     # (M, 2) in x-z
    cap2d, cap_t = _cap(g, sec, h, cfg.mill.mesh_cap_edge_mm * 1e-3)
    return _closed_prism(sec, g.length_m, _n_axial(cfg, g), cap2d, cap_t)


def mesh_quality(mesh: trimesh.Trimesh) -> dict:
    """Smallest angle (deg), longest edge (m), watertightness."""
    ang = np.degrees(mesh.face_angles)
    return {"min_angle_deg": float(ang.min()), "max_edge_m": float(mesh.edges_unique_length.max()),
            "watertight": bool(mesh.is_watertight), "n_faces": int(len(mesh.faces))}


def write_stl(mesh: trimesh.Trimesh, path: str | Path) -> Path:
    """ASCII STL (LIGGGHTS cannot read binary STL), written atomically (a link at path is replaced,
    never followed: pygrind.fileio)."""
    text = mesh.export(file_type="stl_ascii")
    return atomic_write_text(path, text if isinstance(text, str) else text.decode("utf-8"))


def estimate_triangles(cfg: MillConfig, geometry: DrumGeometry) -> int:
    """About how many triangles the shell, drum and lifter meshes of cfg have together, from the
    edge lengths alone (nothing is built): a guard against conditions whose meshes would take
    minutes to build and LIGGGHTS hours to use."""
    g = geometry
    n_shell, nz = shell_facet_count(cfg, g), _n_axial(cfg, g)
    h_cap = max(cfg.mill.mesh_max_edge_mm, cfg.mill.mesh_cap_edge_mm) * 1e-3
    cap = n_shell + 2.5 * math.pi * g.radius_m ** 2 / h_cap ** 2           # rings of equilateral triangles
    side = 2 * n_shell * nz
    lifters = 0
    if g.n_lifters and g.lifter_height_m > 0:
        per = 2 * (2 * g.lifter_height_m + 2 * g.radius_m * math.radians(cfg.mill.lifter_half_angle_deg))
        lifters = g.n_lifters * 2 * nz * max(3, math.ceil(per / LIFTER_PROFILE_EDGE_M))
    return int(2 * (side + 2 * cap) + lifters)        # drum and shell meshes, each with two caps


def _extrude_polyline(pts2d: np.ndarray, length: float, nz: int, closed: bool):
    """Quad strip of a 2-D polyline (x-z) extruded along y in [0, length], split into triangles."""
    M = len(pts2d)
    ys = np.linspace(0.0, length, nz + 1)
    verts = np.array([[x, y, z] for y in ys for (x, z) in pts2d])
    faces = []
    segs = M if closed else M - 1
    for k in range(nz):
        a, b = k * M, (k + 1) * M
        for i in range(segs):
            i1 = (i + 1) % M
            faces.append((a + i, b + i, a + i1))
            faces.append((a + i1, b + i, b + i1))
    return verts, np.array(faces)


def shell_facet_count(cfg: MillConfig, geometry: DrumGeometry) -> int:
    """Facets around the shell: its vertices sit at polar angles 2 pi k / n (atan2(z, x)), radius R."""
    g = geometry
    return max(12, math.ceil(2 * math.pi * g.radius_m / (cfg.mill.mesh_max_edge_mm * 1e-3)))


def shell_mesh(cfg: MillConfig, geometry: DrumGeometry) -> trimesh.Trimesh:
    """Engine mesh 1 with shell_wall = 'facets': the bare shell polygon with both end caps (no
    lifters), normals inward.

    LIGGGHTS keeps it still and gives it the drum's surface angular velocity (`surface_ang_vel`), which
    is exact for a surface of revolution and avoids moving its triangles every step.
    """
    g = geometry
    h = cfg.mill.mesh_max_edge_mm * 1e-3
    n = shell_facet_count(cfg, g)
    a = 2 * math.pi * np.arange(n) / n
    circle = np.c_[g.radius_m * np.cos(a), g.radius_m * np.sin(a)]
    cap2d, cap_t = _disk(circle, h, cfg.mill.mesh_cap_edge_mm * 1e-3)
    return _closed_prism(circle, g.length_m, _n_axial(cfg, g), cap2d, cap_t)


def caps_mesh(cfg: MillConfig, geometry: DrumGeometry) -> trimesh.Trimesh:
    """Engine mesh 1 with shell_wall = 'cylinder': the two end caps y = 0 and y = L, normals into the
    mill. Their rim is the polygon of `shell_facet_count` sides circumscribing the shell circle, so
    that the caps reach the cylinder wall everywhere (an inscribed rim would leave a sliver of
    R(1 - cos(pi/n)) uncovered next to it)."""
    g = geometry
    h = cfg.mill.mesh_max_edge_mm * 1e-3
    n = shell_facet_count(cfg, g)
    a = 2 * math.pi * np.arange(n) / n
    r_rim = g.radius_m / math.cos(math.pi / n)
    cap2d, cap_t = _disk(np.c_[r_rim * np.cos(a), r_rim * np.sin(a)], h, cfg.mill.mesh_cap_edge_mm * 1e-3)
    verts, faces, nv = [], [], 0
    for y, flip in ((0.0, True), (g.length_m, False)):
        verts.append(np.c_[cap2d[:, 0], np.full(len(cap2d), y), cap2d[:, 1]])
        faces.append((cap_t[:, ::-1] if flip else cap_t) + nv)
        nv += len(cap2d)
    mesh = _trimesh().Trimesh(np.vstack(verts), np.vstack(faces), process=True)
    # the cap at y = 0 faces +y, the one at y = L faces -y (into the mill)
    normals = mesh.face_normals[:, 1]
    at0 = mesh.triangles_center[:, 1] < 0.5 * g.length_m
    if not (np.all(normals[at0] > 0.99) and np.all(normals[~at0] < -0.99)):
        raise RuntimeError("caps mesh: normals do not point into the mill (bug in mesh construction)")
    return mesh


def engine_meshes(cfg: MillConfig, geometry: DrumGeometry) -> dict[str, trimesh.Trimesh]:
    """The meshes LIGGGHTS is given (world frame; `write_engine_stl` writes them): "shell" (the end
    caps with shell_wall = 'cylinder', whose cylinder is LIGGGHTS' primitive wall; the faceted
    shell with its caps with 'facets') and "lifters" (absent without lifters)."""
    out = {"shell": caps_mesh(cfg, geometry) if cfg.mill.shell_wall == "cylinder" else shell_mesh(cfg, geometry)}
    lm = lifter_mesh(cfg, geometry)
    if lm is not None:
        out["lifters"] = lm
    return out


def write_engine_stl(mesh: trimesh.Trimesh, path: str | Path) -> Path:
    """A world-frame mesh written as ASCII STL in LIGGGHTS' engine frame (pygrind.engine.frame)."""
    return write_stl(_trimesh().Trimesh(to_engine(mesh.vertices), mesh.faces.copy(), process=False), path)


#: longest edge of the lifter profile (m), whatever mill.mesh_max_edge_mm (see lifter_mesh)
LIFTER_PROFILE_EDGE_M = 0.024
#: longest / shortest edge of a lifter triangle: its smallest angle is then above atan(1/40) = 1.4 deg,
#: clear of LIGGGHTS' 0.5 deg warning for skewed moving meshes (surface_mesh_I.h). Each triangle of a
#: mesh costs LIGGGHTS every step, so the lifters' flat faces are not cut along the axis more than that
LIFTER_MAX_ASPECT = 40.0


def lifter_mesh(cfg: MillConfig, geometry: DrumGeometry) -> trimesh.Trimesh | None:
    """Engine mesh 2: the lifters' exposed faces (two sides and the top), rotated by `move/mesh`.

    The sides are extended 1 mm beyond the shell so no gap opens between the faceted shell and a lifter.
    Normals point away from the lifter body. None if the mill has no lifters.
    """
    g = geometry
    if g.n_lifters == 0 or g.lifter_height_m <= 0:
        return None
    # the lifter faces are planes: finer edges add moving triangles (cost) and no geometry, so the
    # profile keeps edges up to LIFTER_PROFILE_EDGE_M even when the shell facets are finer, and the
    # faces run along the axis in as few segments as keep every triangle's aspect ratio at most
    # LIFTER_MAX_ASPECT
    h = max(cfg.mill.mesh_max_edge_mm * 1e-3, LIFTER_PROFILE_EDGE_M)
    shortest = min(g.top_width_m, g.lifter_height_m, h)
    nz = max(1, math.ceil(g.length_m / (LIFTER_MAX_ASPECT * shortest)))
    vl, fl, nv = [], [], 0
    for p in g.lifter_polygons():
        b0, t0, t1, b1 = p
        ext0 = b0 + (b0 - t0) / np.linalg.norm(b0 - t0) * 1e-3
        ext1 = b1 + (b1 - t1) / np.linalg.norm(b1 - t1) * 1e-3
        pts = [ext0]
        for a, b in ((ext0, t0), (t0, t1), (t1, ext1)):
            n = max(1, math.ceil(np.linalg.norm(b - a) / h))
            pts += [a + (b - a) * k / n for k in range(1, n + 1)]
        v, f = _extrude_polyline(np.array(pts), g.length_m, nz, closed=False)
        vl.append(v)
        fl.append(f + nv)
        nv += len(v)
    mesh = _trimesh().Trimesh(np.vstack(vl), np.vstack(fl), process=True)
    # each profile runs base(-s) -> top -> base(+s), i.e. with growing polar angle, so the extruded
    # normals point away from the axis, into the lifter body: flip them towards the free space
    mesh.invert()
    return mesh


#: names of the default drum meshes shipped with the package (thesis base case; pygrind/data/meshes,
#: regenerated by its make_meshes.py; the repository's meshes/ is a link to that folder)
DEFAULT_MESHES = ("drum", "shell", "lifters")


def default_mesh_path(name: str):
    """The shipped default mesh `name` (drum, shell or lifters) as an importlib.resources Traversable
    (a file on disk for a normal install; read it with .read_text() or importlib.resources.as_file)."""
    if name not in DEFAULT_MESHES:
        raise ValueError(f"default mesh {name!r}; allowed: {', '.join(DEFAULT_MESHES)}")
    return resources.files("pygrind").joinpath("data").joinpath("meshes").joinpath(f"{name}.stl")
