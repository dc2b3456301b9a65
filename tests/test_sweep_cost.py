"""Sweep cost projection (pygrind.scaleup.cost): work per point, measured throughput, scheduling."""
import json

import pytest

from pygrind.config import load_config
from pygrind.errors import UserError
from pygrind.quantities import mill_quantities
from pygrind.scaleup.cost import makespan_s, measured_throughput, point_work


def test_point_work_is_particles_times_steps_and_grows_with_J():
    cfg = load_config(None, ["sim.settle_time_s=0.5", "sim.stabilization_time_s=1", "sim.record_time_s=2"])
    d = mill_quantities(cfg)
    assert point_work(cfg) == pytest.approx((d.n_balls + d.n_rocks) * 3.5 / d.dt)
    # J = 0.4 at the same U: twice the balls and twice the rocks in the interstices, same time step
    assert point_work(load_config(None, ["balls.filling_J=0.4", "sim.settle_time_s=0.5",
                                         "sim.stabilization_time_s=1", "sim.record_time_s=2"])) == \
        pytest.approx(2 * point_work(cfg), rel=0.05)


def test_makespan_schedules_longest_first():
    assert makespan_s([10, 10, 10, 10], 1.0, 2) == 20
    assert makespan_s([30, 10, 10, 10], 1.0, 2) == 30        # the long job alone on one slot
    assert makespan_s([5, 4, 3, 3, 3], 2.0, 1) == pytest.approx(9.0)
    with pytest.raises(UserError, match="slots"):
        makespan_s([1], 1.0, 0)


def test_measured_throughput_from_finished_points(tmp_path):
    """Two points of 1e6 particle-steps side by side (100 s and 300 s, both ending at the same time)
    and a failed one: the machine did 2e6 particle-steps in the 300 s span."""
    for name, wall, status in (("a", 100.0, "complete"), ("b", 300.0, "complete"), ("c", 1.0, "failed")):
        d = tmp_path / "points" / name
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps({
            "status": status, "steps": {"settle": 1000, "rotate": 9000},
            "counts": {"n_balls_expected": 70, "n_rocks_expected": 30},
            "wall_time_s": {"settle": wall * 0.1, "rotate": wall * 0.9, "extract_after_engine": 0.0},
            "finished_at": "2026-12-17T11:00:00+0000"}))
    t = measured_throughput(tmp_path, cores=2)
    assert t.n_points == 2 and t.per_point == pytest.approx((1e6 / 300 + 1e6 / 100) / 2)
    assert t.machine == pytest.approx(2e6 / 300) and t.per_core == pytest.approx(1e6 / 300)
    with pytest.raises(UserError, match="no complete point"):
        measured_throughput(tmp_path / "nothing")


def test_throughput_counts_only_the_time_points_ran(tmp_path):
    """A sweep resumed a day later: the night between its sessions is not machine time."""
    from pygrind.scaleup.cost import busy_s
    assert busy_s([0, 50, 1000], [100, 120, 1100]) == 220
    assert busy_s([], []) == 0
    for name, end in (("a", "2026-12-17T11:00:00+0000"), ("b", "2026-12-18T11:00:00+0000")):
        d = tmp_path / "points" / name
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps({
            "status": "complete", "steps": {"settle": 1000, "rotate": 9000},
            "counts": {"n_balls_expected": 70, "n_rocks_expected": 30},
            "wall_time_s": {"settle": 10.0, "rotate": 90.0}, "finished_at": end}))
    t = measured_throughput(tmp_path, cores=2)
    assert t.machine == pytest.approx(2e6 / 200)


def test_projection_says_where_its_number_comes_from(tmp_path):
    from pygrind.scaleup.cost import format_duration, project
    d = tmp_path / "points" / "a"
    d.mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps({
        "status": "complete", "steps": {"settle": 1000, "rotate": 9000},
        "counts": {"n_balls_expected": 70, "n_rocks_expected": 30},
        "wall_time_s": {"settle": 10.0, "rotate": 90.0}, "finished_at": "2026-12-17T11:00:00+0000"}))
    pr = project([1e6, 1e6, 2e6], tmp_path, slots=2)        # 1e4 particle-steps/s per point
    assert pr.wall_s == pytest.approx(200.0)                 # the 2e6 point alone, the two others beside it
    assert "about 3 min" in pr.describe() and f"the 1 finished point(s) of {tmp_path}" in pr.describe()
    assert [format_duration(x) for x in (45, 600, 4 * 3600, 5 * 86400)] == ["45 s", "10 min", "4.0 h", "5.0 days"]
    with pytest.raises(UserError, match="no complete point"):
        project([1e6], tmp_path / "empty", 1)
