import math
import re

import numpy as np
import pytest
import trimesh

from pygrind.config import MillConfig
from pygrind.engine.deck import RECORD_LEAD_S, build_deck
from pygrind.engine.dumps import contact_dump_lines
from pygrind.engine.frame import to_world
from pygrind.engine.mesh import (LIFTER_MAX_ASPECT, caps_mesh, drum_mesh, engine_meshes, lifter_mesh, mesh_quality,
                                 shell_facet_count, shell_mesh, write_engine_stl)
from pygrind.engine.profile import LiggghtsProfile
from pygrind.errors import UserError
from pygrind.geometry import DrumGeometry
from pygrind.quantities import mill_quantities


def test_lifter_dimensions_fig_3_1():
    g = DrumGeometry.from_config(MillConfig())
    p = g.lifter_local()
    R = 0.1
    # base corners on the shell at +-1.8 deg
    assert np.hypot(*p[0]) == pytest.approx(R) and np.hypot(*p[3]) == pytest.approx(R)
    assert math.degrees(math.atan2(p[3, 1], p[3, 0])) == pytest.approx(1.8)
    base, top = p[3, 1] - p[0, 1], p[2, 1] - p[1, 1]
    assert top / base == pytest.approx(0.8)
    assert p[0, 0] - p[1, 0] == pytest.approx(0.012)  # height 12 mm
    polys = g.lifter_polygons()
    assert polys.shape == (8, 4, 2)
    ang = np.degrees(np.arctan2(polys[:, :, 1].mean(1), polys[:, :, 0].mean(1))) % 360
    assert np.diff(np.sort(ang)) == pytest.approx([45] * 7)


@pytest.mark.parametrize("h", [8.0, 12.0, 16.0])
def test_drum_mesh_watertight_with_caps_and_lifters(h):
    cfg = MillConfig().replace(mill={"lifter_height_mm": h})
    m = drum_mesh(cfg, DrumGeometry.from_config(cfg))
    q = mesh_quality(m)
    assert q["watertight"] and m.is_winding_consistent
    assert q["min_angle_deg"] > 3.0  # LIGGGHTS refuses slivers
    g = DrumGeometry.from_config(cfg)
    lifter_area = 0.5 * (g.base_width_m + g.top_width_m) * g.lifter_height_m
    # enclosed volume = (polygonal) cylinder minus the lifter prisms; normals point into the free space
    vol = -m.volume
    cyl = math.pi * 0.1 ** 2 * 0.16
    assert vol < cyl
    assert vol == pytest.approx(cyl - 8 * lifter_area * 0.16, rel=0.01)
    lo, hi = m.bounds
    assert lo[1] == pytest.approx(0) and hi[1] == pytest.approx(0.16)


def test_engine_meshes():
    cfg = MillConfig()
    g = DrumGeometry.from_config(cfg)
    s, l = shell_mesh(cfg, g), lifter_mesh(cfg, g)
    assert s.is_watertight and s.volume < 0  # normals inward
    r = np.hypot(s.vertices[:, 0], s.vertices[:, 2])
    assert r.max() == pytest.approx(0.1)
    assert mesh_quality(s)["min_angle_deg"] > 3
    # the moving triangles are a wall cost: the lifters keep a coarse profile and run along the axis
    # in as few segments as keep the aspect ratio at most LIFTER_MAX_ASPECT (above LIGGGHTS' 0.5 deg)
    assert mesh_quality(l)["min_angle_deg"] > math.degrees(math.atan(1 / LIFTER_MAX_ASPECT)) - 0.01 > 0.5
    assert len(l.faces) == 48
    # the still shell is fine enough that the charge does not ride over facet corners (< 0.1 mm flats)
    rim = s.vertices[r > 0.1 - 1e-9]
    n_facets = len(np.unique(np.round(np.arctan2(rim[:, 2], rim[:, 0]), 9)))
    assert 0.1 * (1 - math.cos(math.pi / n_facets)) < 1e-4
    # lifter faces reach from the shell to 12 mm inward
    rl = np.hypot(l.vertices[:, 0], l.vertices[:, 2])
    g = DrumGeometry.from_config(cfg)
    assert rl.min() == pytest.approx(math.hypot(g.base_distance_m - 0.012, g.top_width_m / 2), abs=1e-9)
    no_lifters = cfg.replace(mill={"n_lifters": 0})
    assert lifter_mesh(no_lifters, DrumGeometry.from_config(no_lifters)) is None
    long = cfg.replace(mill={"length_mm": 1000.0})
    assert len(lifter_mesh(long, DrumGeometry.from_config(long)).faces) == 48 * 5   # 1000 / (40 x 5.03 mm)
    # lifter top faces face the axis (free space)
    c = l.triangles_center
    top = np.isclose(np.hypot(c[:, 0], c[:, 2]), np.hypot(c[:, 0], c[:, 2]).min(), atol=2e-3)
    radial = c[top][:, [0, 2]]
    assert (np.einsum("ij,ij->i", l.face_normals[top][:, [0, 2]], radial) < 0).all()


def test_caps_mesh_and_the_engine_frame(tmp_path):
    """shell_wall = 'cylinder': LIGGGHTS is given the end caps as a mesh (the cylinder is its primitive
    wall), their rim circumscribing the circle; engine meshes are written in the engine frame."""
    cfg = MillConfig()
    g = DrumGeometry.from_config(cfg)
    caps = caps_mesh(cfg, g)
    y = caps.vertices[:, 1]
    assert set(np.round(y, 12)) == {0.0, 0.16}
    n = shell_facet_count(cfg, g)
    r = np.hypot(caps.vertices[:, 0], caps.vertices[:, 2])
    assert r.max() == pytest.approx(0.1 / math.cos(math.pi / n), rel=1e-12)   # rim outside the circle
    rim = caps.vertices[r > 0.1]
    assert len(rim) == 2 * n                                                  # every rim vertex, both caps
    at0 = caps.triangles_center[:, 1] < 0.08
    assert (caps.face_normals[at0, 1] > 0.999).all() and (caps.face_normals[~at0, 1] < -0.999).all()
    assert set(engine_meshes(cfg, g)) == {"shell", "lifters"}
    assert len(engine_meshes(cfg, g)["shell"].faces) == len(caps.faces)
    assert len(engine_meshes(cfg.replace(mill={"shell_wall": "facets"}), g)["shell"].faces) == len(shell_mesh(cfg, g).faces)
    write_engine_stl(caps, tmp_path / "caps.stl")
    back = trimesh.load(tmp_path / "caps.stl")
    assert np.allclose(np.sort(back.vertices[:, 0]), np.sort(caps.vertices[:, 1]), atol=1e-12)   # x_e = y
    assert np.allclose(to_world(back.triangles_center).mean(axis=0), caps.triangles_center.mean(axis=0), atol=1e-6)


def _matrix(deck_text, name):
    m = re.search(rf"property/global {name} peratomtypepair (\d+) ([^\n]*)", deck_text)
    n = int(m.group(1))
    return np.array([float(v) for v in m.group(2).split()]).reshape(n, n)


def test_deck_has_per_pair_kn_eq_2_41_and_damping():
    cfg = MillConfig()
    d = mill_quantities(cfg)
    deck = build_deck(cfg, d)
    for name in ("settle.in", "rotate.in"):
        text = deck.decks[name]
        kn = _matrix(text, "kn")
        assert kn == pytest.approx(d.contacts.kn, rel=1e-9)
        r = d.type_diameter() / 2
        # rock type 2 against rock type 3, by hand from Eq. 2.41-2.43
        es = 1 / (2 * (1 - 0.2 ** 2) / 5e8)
        assert kn[1, 2] == pytest.approx(0.094 * es * r[1] * r[2] / (r[1] + r[2]), rel=1e-9)
        assert _matrix(text, "gamman_abs") == pytest.approx(d.contacts.cn, rel=1e-9)
        assert "hard_particles  yes" in text
        assert "rolling_friction cdt" in text and "absolute_damping on" in text
    assert f"timestep        {d.dt:.8g}" in deck.decks["rotate.in"]
    assert "surface_ang_vel" in deck.decks["rotate.in"] and "move/mesh mesh lifters rotate" in deck.decks["rotate.in"]
    # balls first, on a lattice (no two closer than a diameter, whole balls inside the clear
    # cylinder), then the rocks from large to small with insert/pack; particles_in_region is cumulative
    st = deck.decks["settle.in"]
    xyz = to_world(np.array(re.findall(r"create_atoms 1 single (\S+) (\S+) (\S+) units box", st), float))
    assert len(xyz) == d.n_balls == 70 and f"set type 1 diameter {d.type_diameter()[0]:.8g}" in st
    from scipy.spatial.distance import pdist

    from pygrind.geometry import DrumGeometry
    g = DrumGeometry.from_config(cfg)
    assert pdist(xyz).min() > 25.4e-3 and np.hypot(xyz[:, 0], xyz[:, 2]).max() + 12.7e-3 < g.inner_clear_radius_m()
    ins = re.findall(r"distributiontemplate pdd(\d+) .* particles_in_region (\d+) ", st)
    assert [int(t) for t, _ in ins] == list(range(2, 1 + len(d.type_diameter())))
    counts = np.diff([d.n_balls] + [int(c) for _, c in ins])
    assert list(counts) == [int(c) for c in d.rock_counts]
    # J = 0.4 fits the lattice (random insertion jammed at 115 of 141 balls); J = 0.9 does not
    assert len(re.findall("create_atoms 1", build_deck(cfg.replace(balls={"filling_J": 0.4}), mill_quantities(cfg.replace(balls={"filling_J": 0.4}))).decks["settle.in"])) == 141
    with pytest.raises(UserError, match="balls: .* do not fit"):
        build_deck(cfg.replace(balls={"filling_J": 0.9}), mill_quantities(cfg.replace(balls={"filling_J": 0.9})))
    # soft start: capped steps (1 m/s), then nve/sphere for the rest of the settling time
    soft = re.search(r"fix\s+integr all nve/limit absolute (\S+)\n(?:.*\n)*?run\s+(\d+)\nunfix\s+integr\nfix\s+integr all "
                     r"nve/sphere\nrun\s+(\d+)", st)
    assert soft, st
    assert float(soft.group(1)) == pytest.approx(1.0 * d.dt, rel=1e-5)
    assert int(soft.group(2)) == round(0.01 / d.dt) and int(soft.group(2)) + int(soft.group(3)) == deck.steps["settle"]
    assert deck.columns["snapshots"]["radius"] == "m"
    # the shell cylinder, one primitive wall per type turning at omega R / (R - r) (engine axis -x);
    # contact dumps only in the second run, from RECORD_LEAD_S before the end of the stabilisation
    assert len(re.findall(r"^run\s", deck.decks["rotate.in"], re.M)) == 1      # no contact dumps: one run
    one = {"settle": 1, "stabilize": 1, "rotate": 1}      # one rank throughout: one rotate deck, two runs
    deck = build_deck(cfg, d, energy_lines=contact_dump_lines, ranks=one)
    assert "stabilize.in" not in deck.decks and "stabilize" not in deck.steps
    rot = deck.decks["rotate.in"]
    walls = re.findall(r"fix\s+cyl(\d+) wall_t\1 wall/gran .* xcylinder 0.1 0.0 0.0 shear y (\S+)", rot)
    assert [int(t) for t, _ in walls] == list(range(1, len(d.type_diameter()) + 1))
    assert [float(w) for _, w in walls] == pytest.approx(-d.omega * 0.1 / (0.1 - d.type_diameter() / 2), rel=1e-9)
    assert "shear" not in "".join(ln for ln in st.splitlines() if "xcylinder" in ln)          # still in the settle
    assert st.count("group           wall_t1 type 1") == 2          # again after the particles exist
    runs = [int(n) for n in re.findall(r"^run\s+(\d+)$", rot, re.M)]
    assert len(runs) == 2 and sum(runs) == deck.steps["rotate"]
    assert rot.index(f"run             {runs[0]}") < rot.index("dump dcpair") < rot.index(f"run             {runs[1]}")
    first = deck.energy["first_step"]
    assert first == deck.steps["settle"] + runs[0] and first % deck.energy["every"] == 0
    t_first = first * d.dt - deck.energy["t_stabilization_s"]
    assert -RECORD_LEAD_S - deck.energy["every"] * d.dt < t_first <= -RECORD_LEAD_S + deck.energy["every"] * d.dt
    assert "variable        x atom z" in rot and "id type radius mass v_x v_y v_z v_vx v_vy v_vz" in rot
    # the default ranks (2; the recording on 1 beside the extractor): the stabilisation is a deck of
    # its own on both ranks, from the settled bed to a restart at the first dumped step
    split = build_deck(cfg, d, energy_lines=contact_dump_lines)
    stab, rec = split.decks["stabilize.in"], split.decks["rotate.in"]
    assert split.steps == {**deck.steps, "stabilize": runs[0]} and split.energy == deck.energy
    assert re.findall(r"^run\s+(\d+)$", stab, re.M) == [str(runs[0])]
    assert re.findall(r"^run\s+(\d+)$", rec, re.M) == [str(runs[1])]
    assert "read_restart    post/settled.restart" in stab and "write_restart   post/stabilized.restart" in stab
    assert "read_restart    post/stabilized.restart" in rec and "write_restart   post/final.restart" in rec
    assert "dump dc" not in stab and "compute cpgl" not in stab and "dump dcpair" in rec
    assert "dump_modify     snap sort id append yes" in rec and "dump_modify     snap sort id\n" in stab
    assert "file post/torque_stabilize.txt" in stab and "file post/torque.txt" in rec
    assert re.search(r"^processors\s+2 1 1$", stab, re.M) and re.search(r"^processors\s+1 1 1$", rec, re.M)
    assert split.files["log_stabilize"] == "log.stabilize"
    # apart from the restart, the runs, the dumps and their files, the two decks are the one deck
    drop = re.compile(r"^(#|read_restart|write_restart|run |dump|compute cpgl|compute cwgl|fix\s+torq|processors)")
    body = [ln for ln in deck.decks["rotate.in"].splitlines() if ln and not drop.match(ln)]
    assert [ln for ln in stab.splitlines() if ln and not drop.match(ln)] == body
    assert [ln for ln in rec.splitlines() if ln and not drop.match(ln)] == body


def test_deck_rejects_unsafe_text():
    with pytest.raises(Exception):
        MillConfig(name="x\nshell rm -rf /").validate()


def test_processor_grid_splits_the_axis_first():
    """2 ranks on the base case split the drum axis y (the charge is uniform along it); ranks the
    axis cannot hold at two cutoffs per slab go to x. With energy extraction the rotate stage keeps
    a core for the extractor (the profile's extractor_core)."""
    from pygrind.engine.deck import stage_ranks
    from pygrind.engine.profile import LiggghtsProfile

    def grid(n, deck="settle.in", energy="default", **mill):
        cfg = MillConfig().replace(mill=mill or {}, energy={"mode": energy})
        text = build_deck(cfg, mill_quantities(cfg), ranks=stage_ranks(cfg, LiggghtsProfile(n_ranks=n))).decks[deck]
        return re.search(r"^processors\s+(\d+) (\d+) (\d+)$", text, re.M).groups()
    # the engine frame (pygrind.engine.frame): the drum axis is the engine's x, the world's x its z
    assert grid(1) == ("1", "1", "1")
    assert grid(2) == ("2", "1", "1")
    assert grid(8) == ("2", "1", "4")          # 180 mm box / 27 mm cutoff: at most 3 slabs
    assert grid(2, length_mm=60.0) == ("1", "1", "2")   # too short to split
    assert grid(2, "rotate.in") == ("1", "1", "1")      # 1 rank + the extractor
    assert grid(2, "rotate.in", energy="off") == ("2", "1", "1")
    assert grid(1, "rotate.in") == ("1", "1", "1")
    assert grid(3, "rotate.in") == ("2", "1", "1")


def test_stage_ranks():
    from pygrind.engine.deck import stage_ranks
    from pygrind.engine.profile import LiggghtsProfile
    cfg = MillConfig()
    assert stage_ranks(cfg) == stage_ranks(cfg, LiggghtsProfile()) == {"settle": 2, "stabilize": 2, "rotate": 1}
    assert stage_ranks(cfg, LiggghtsProfile(extractor_core=False)) == {"settle": 2, "stabilize": 2, "rotate": 2}
    assert stage_ranks(cfg.replace(energy={"mode": "off"}), LiggghtsProfile(n_ranks=4)) == \
        {"settle": 4, "stabilize": 4, "rotate": 4}
    assert stage_ranks(cfg, LiggghtsProfile(n_ranks=1)) == {"settle": 1, "stabilize": 1, "rotate": 1}


def test_insertion_shortfall_is_an_error_naming_the_type():
    """Settle logs of real LIGGGHTS runs (tiny condition, U = 0.5, balls inserted after the rocks, a
    trial order): with insert/pack's default 50 attempts 12 of 70 balls found no room (LIGGGHTS only
    warns); with maxattempt 5000 all did."""
    from pathlib import Path

    from pygrind.engine.logparse import inserted_per_fix
    from pygrind.engine.runner import check_insertion
    from pygrind.errors import EngineError
    fix = Path(__file__).parent / "fixtures" / "liggghts_logs"
    short, ok = fix / "settle_balls_short.log", fix / "settle_ok.log"
    expected = [70, 55, 67, 83, 102, 126]
    assert inserted_per_fix(short.read_text()) == dict(zip(range(1, 7), [58] + expected[1:]))
    assert inserted_per_fix(ok.read_text()) == dict(zip(range(1, 7), expected))
    assert "maxattempt 5000" in ok.read_text() and "maxattempt" not in short.read_text()
    diam = np.array([25.4e-3, 9.44e-3, 8.8e-3, 8.2e-3, 7.7e-3, 7.2e-3])
    check_insertion(ok, dict(enumerate(expected, start=1)), diam)
    with pytest.raises(EngineError, match=r"placed only 58 of 70 particles of atom type 1 \(25.4 mm"):
        check_insertion(short, dict(enumerate(expected, start=1)), diam)
    # a deck records what each of its insert/pack fixes must place: the rocks (the balls are on a lattice)
    d = mill_quantities(MillConfig())
    assert build_deck(MillConfig(), d).inserted == {t: int(c) for t, c in enumerate(d.rock_counts, start=2)}


def test_prepare_run_builds_the_geometry_once(tmp_path, monkeypatch):
    """Derive once: meshes, deck and dump spec share the one DrumGeometry of mill_quantities()."""
    from pygrind.engine.runner import prepare_run
    from pygrind.geometry import DrumGeometry
    calls = []
    orig = DrumGeometry.from_config.__func__

    def counting(cls, cfg):
        calls.append(cfg.name)
        return orig(cls, cfg)
    monkeypatch.setattr(DrumGeometry, "from_config", classmethod(counting))
    cfg = MillConfig()
    run = prepare_run(cfg, tmp_path / "run", mill_quantities(cfg), LiggghtsProfile(), energy_lines=contact_dump_lines)
    assert len(calls) == 1
    assert (tmp_path / "run" / "meshes" / "lifters.stl").exists() and "rotate.in" in run.deck.decks
    assert run.deck.energy["shell"] is None and run.deck.energy["cylinder"]["radius_m"] == run.derived.geometry.radius_m
