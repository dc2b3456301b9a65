"""What a sweep costs: particle-steps per point, the throughput finished points achieved, and the
wall time a sweep would take on a given number of cores.

A point's work is (balls + rocks) x time steps (settling, stabilisation and record at the condition's
time step, :func:`pygrind.quantities.mill_quantities`); the collision-energy extraction and the contact count grow
with it too.  The throughput is measured, never assumed: particle-steps per wall-second of each
finished point of a sweep folder (its summary.json: counts, steps, wall time), on the ranks and the
core sharing that sweep ran with.  The projection schedules the points longest first onto
``cores // procs_per_point`` slots (list scheduling) at that throughput per slot; it holds where each
slot gets what a slot had in the measured sweep (on 2 cores: one rank and its extractor sharing the
machine with another point; one core per point and extractor on a cluster is faster, so the estimate
is an upper bound there).
"""
from __future__ import annotations

import datetime as _dt
import heapq
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import MillConfig
from ..errors import UserError
from ..fileio import read_json_object
from ..quantities import mill_quantities
from ..runfolder import wall_time_s


def point_work(cfg: MillConfig) -> float:
    """Particle-steps of one point: (balls + rocks) x (settle + stabilisation + record) / dt."""
    d = mill_quantities(cfg)
    s = cfg.sim
    return float((d.n_balls + d.n_rocks) * (s.settle_time_s + s.stabilization_time_s + s.record_time_s) / d.dt)


@dataclass(frozen=True)
class Throughput:
    """What the finished points of a sweep folder achieved on the machine they ran on."""
    per_point: float             # particle-steps per wall-second of one point (median over the points)
    machine: float               # particle-steps per second of the whole machine: all the points' work
                                 # over the time at least one of them ran (sessions apart do not count)
    per_core: float              # machine / cores
    cores: int                   # cores of that machine
    n_points: int
    source: str

    def describe(self) -> str:
        return (f"measured on {self.n_points} finished points of {self.source}: {self.machine:.3g} particle-steps/s "
                f"on {self.cores} cores ({self.per_core:.3g} per core; one point {self.per_point:.3g})")


def measured_throughput(sweep_dir: str | Path, cores: int | None = None) -> Throughput:
    """The throughput of the complete points of a sweep folder (summary.json of points/*: counts,
    steps, wall time, finish time), run on one machine of `cores` cores (default: this machine's)."""
    sd = Path(sweep_dir)
    rates, works, starts, ends = [], [], [], []
    for s_path in sorted(sd.glob("points/*/summary.json")):
        try:
            s = read_json_object(s_path, "run summary")
        except (OSError, UserError):
            continue
        if s.get("status") != "complete":
            continue
        steps = sum((s.get("steps") or {}).values())
        c = s.get("counts") or {}
        n = c.get("n_balls_expected", 0) + c.get("n_rocks_expected", 0)
        wall = wall_time_s(s)
        if steps > 0 and n > 0 and wall > 0:
            rates.append(n * steps / wall)
            works.append(n * steps)
            try:
                end = _dt.datetime.strptime(s["finished_at"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
            except (KeyError, ValueError):
                end = math.nan
            starts.append(end - wall)
            ends.append(end)
    if not rates:
        raise UserError(f"{sd}: no complete point with counts, steps and wall time to measure a throughput on")
    span = busy_s(starts, ends) if all(map(math.isfinite, ends)) else sum(works) / min(rates)
    cores = int(cores or os.cpu_count() or 1)
    machine = sum(works) / span
    return Throughput(float(np.median(rates)), machine, machine / cores, cores, len(rates), str(sd))


def busy_s(starts: list[float], ends: list[float]) -> float:
    """Length (s) of the union of the intervals [start, end]: the time at least one point ran, so a
    sweep resumed a day later is not taken to have run all night."""
    total, cur_s, cur_e = 0.0, None, None
    for s, e in sorted(zip(starts, ends)):
        if cur_e is None or s > cur_e:
            if cur_e is not None:
                total += cur_e - cur_s
            cur_s, cur_e = s, e
        else:
            cur_e = max(cur_e, e)
    return total + ((cur_e - cur_s) if cur_e is not None else 0.0)


def makespan_s(works: list[float], per_slot: float, slots: int) -> float:
    """Wall time (s) of running jobs of the given work (particle-steps) on `slots` slots, longest first,
    each slot at per_slot particle-steps per second."""
    if slots < 1:
        raise UserError(f"slots = {slots}; allowed [1, inf)")
    heap = [0.0] * slots
    for w in sorted(works, reverse=True):
        heapq.heappush(heap, heapq.heappop(heap) + w / per_slot)
    return max(heap)


def format_duration(s: float) -> str:
    """'45 s', '12 min', '3.4 h' or '2.1 days'."""
    if not math.isfinite(s):
        return "an unknown time"
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


@dataclass(frozen=True)
class Projection:
    """The wall time of running points of the given work, at a measured throughput."""
    wall_s: float
    n_points: int
    work: float                  # particle-steps
    slots: int                   # points at a time
    throughput: Throughput

    def describe(self) -> str:
        t = self.throughput
        return (f"{self.n_points} point(s), {self.work:.3g} particle-steps, {min(self.slots, self.n_points)} at a "
                f"time: about {format_duration(self.wall_s)}, at {t.per_point:.3g} particle-steps/s per point "
                f"(the median of the {t.n_points} finished point(s) of {t.source})")


def project(works: list[float], sweep_dir: str | Path, slots: int) -> Projection:
    """Wall time of points of the given works (particle-steps), `slots` at a time, each at the
    per-point throughput the finished points of sweep_dir achieved (the same sweep folder: the same
    ranks per point and core sharing).  UserError if sweep_dir has no finished point to measure on."""
    thr = measured_throughput(sweep_dir)
    return Projection(makespan_s(works, thr.per_point, slots) if works else 0.0, len(works),
                      float(sum(works)), slots, thr)
