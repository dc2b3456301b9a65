"""Cycle manager of the in-DEM grinding simulation (Lee 2022, §3.3, §3.4.1, Fig. 3.5).

GRIND_DIR layout::

    state.json                 atomic (tmp + rename) after every completed cycle: settings, config,
                               population, ledgers, top-size curve, per-cycle records
    cycle_NNN/population.json  the cycle's input population (balls + rocks with their E_0, E_b)
    cycle_NNN/seg_K/           one LIGGGHTS run (settle + rotate, energy.h5) of that population
    cycle_NNN/cycle.json       the cycle's outcome (written after the regeneration)
    summary.json, figures/     refreshed after every cycle

One cycle: a fresh settle + rotate run of the current population with energy extraction; the
stabilised collisions are replayed with the seeded per-collision rule (:mod:`pygrind.grind.decide`)
until the unbroken top-size mass reaches ``cycle_fraction`` of its value at the cycle's start (or
the final level ``until``, whichever is higher).  If the recording window ends first, another
segment of the same population runs (up to ``max_segments``).  Then broken rocks are replaced by
their progeny (:mod:`pygrind.grind.population`).  Grinding time counts only recorded
(post-stabilisation) time.

Rates (1/min): the grind's first-order slope (``first_order_analysis``), S from the first cycle's
basic energy data (``basic_rate``: Eq. 3.20, S_slope, S_window), and per cycle the seeded rate
ln(top_start/top_end)/duration and its own energy data's (``S_expected_seg1_per_min``).

A killed grind resumes from state.json.  Segments, record planning and resuming in detail:
docs/validation.md (in-DEM grinding) and docs/robustness.md (resume)."""
from __future__ import annotations

import dataclasses
import functools
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from ..breakage.cyclic import (S_eq320, first_order_fit, first_order_scatter, survival_collision, survival_no_weakening,
                               time_grid_s)
from ..breakage.histories import Histories
from ..breakage.params import BreakageParameterError, Material
from ..breakage.progeny import PROGENY_METHODS, X_MIN_MM
from ..config import MillConfig, dump_toml, from_dict
from ..energy.analysis import record_run_energy
from ..energy.store import EnergyData, load_energy
from ..engine.runner import run_condition
from ..errors import EngineError, UserError
from ..figures import render
from ..fileio import ATOMIC_PARTS, atomic_write_json, claim_output_dir, read_json_object
from ..runfolder import safe_subdir
from ..validation import Bound, check, choice, integer, interval
from .decide import SegmentEvents, decide_segment
from .plots import compare_panel, first_order_panel, last_frames, psd_panel, regeneration_panel, snapshots_panel
from .population import FINES_POLICIES, Population, feed_population, regenerate
from .state import FORMAT, STATE_FILE, GrindState, TopCurve, load_state

__all__ = ["FORMAT", "STATE_FILE", "GrindSettings", "GrindState", "load_state", "run_grind", "write_summary"]

SECONDS_PER_MIN = 60.0


@dataclass
class GrindSettings:
    """Control of a grind (interface units: mm, s)."""
    until: float = 0.1               # stop when the top size holds this fraction of its initial mass
    cycle_fraction: float = 0.7      # end a cycle when the top mass falls to this fraction of its start
    seed: int = 1                    # breakage random numbers (per cycle and segment)
    x_min_mm: float = X_MIN_MM       # lower end of the finest DEM class (1.72 mm, §3.3.2)
    progeny_family: str = "rosin_rammler"
    progeny_method: str = "BII"      # cumulative breakage from the t_n curve: 'BII' (§3.3.2) or 'BI'
    fines: str = "keep"              # progeny below x_min: 'keep' in the finest class (§3.3.2) or 'remove'
    max_segments: int = 4            # DEM segments per cycle before the cycle is ended anyway
    max_cycles: int = 60
    record_margin: float = 1.5
    min_record_s: float = 0.2
    max_record_s: float = 60.0
    material: Material = field(default_factory=Material)

    def __post_init__(self):
        if isinstance(self.material, dict):
            self.material = Material(**self.material)
        bounds = {"until": interval("(0, 1)"), "cycle_fraction": interval("(0, 1)"),
                  "seed": integer(0, 2 ** 63, hi_open=True), "x_min_mm": interval("(0, inf) mm"),
                  "progeny_family": choice("rosin_rammler", "beta"), "progeny_method": choice(*PROGENY_METHODS),
                  "fines": choice(*FINES_POLICIES), "max_segments": integer(1, 1000), "max_cycles": integer(1, 10000),
                  "record_margin": interval("[1, inf)"), "min_record_s": interval("(0, inf) s"),
                  "max_record_s": Bound(self.min_record_s, None, unit="s")}
        for name, bound in bounds.items():
            check(name, getattr(self, name), bound, BreakageParameterError)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["material"] = self.material.to_dict()
        return d


# ------------------------------------------------------------------------------------------ engine
Engine = Callable[[MillConfig, list, Path], Path]


def liggghts_segment(cfg: MillConfig, population: list, run_dir: Path, profile=None) -> Path:
    """One settle + rotate LIGGGHTS run of an explicit population with energy extraction; returns
    run_dir (holding a complete energy.h5). profile: the LiggghtsProfile (None: resolve_profile())."""
    run_condition(cfg, run_dir, population=population, profile=profile)
    record_run_energy(run_dir)
    load_segment_energy(run_dir)
    return run_dir


def load_segment_energy(run_dir: Path) -> EnergyData:
    """energy.h5 of a finished segment. Besides complete = True, a file is accepted whose run
    finished (summary.json status complete), with no truncated frame, and whose last contact frame
    is within one dump interval of the run's end: the rotate stage's step count need not be a
    multiple of the dump interval, so the last frame can fall short of the end by < `every` steps."""
    run_dir = Path(run_dir)
    e = load_energy(run_dir)
    if e.attrs.get("complete", False):
        return e
    try:
        spec = read_json_object(run_dir / "deck_columns.json", "deck columns")["energy"]
        status = read_json_object(run_dir / "summary.json", "run summary").get("status")
        short = float(spec["t_record_end_s"]) - float(e.attrs["t_record_end_s"])
        ok = (status == "complete" and int(e.attrs.get("truncated_frames", 1)) == 0 and
              short <= (int(spec["every"]) + 0.5) * float(spec["dt_s"]))
    except (OSError, KeyError, TypeError, ValueError, UserError) as err:
        raise EngineError(f"{run_dir}: energy.h5 is incomplete and the run folder cannot show why ({err})") from None
    if not ok:
        raise EngineError(f"{run_dir}: energy.h5 is from an interrupted run or extraction (complete = False, "
                          f"run status {status!r}, recording ends {short:.3g} s early); see extract.log")
    return e


def _segment_complete(run_dir: Path) -> bool:
    try:
        load_segment_energy(run_dir)
        return True
    except Exception:   # noqa: BLE001 - missing, half-written or unreadable: rerun
        return False


MAX_MISSING_FRACTION = 0.01


def segment_events(data: EnergyData, pop: Population) -> SegmentEvents:
    """Map the run's particles to the population's rocks (type 2 + species j <-> rocks of species j
    in population order, ids ascending) and keep the stabilised events inside the window.

    A particle LIGGGHTS lost before the settled state was dumped (it leaked through the wall mesh:
    the deck ignores lost atoms) is missing from the run: its rock stays in the population and the
    mass ledger, but receives no collision in this segment (n_missing counts them; more than
    max(2, 1 %) of the rocks missing is an error)."""
    d_sp, n_sp, inv = pop.species()
    parts = data.particles
    ptype = parts["type"].to_numpy(int)
    pid = parts["id"].to_numpy(np.int64)
    ids = np.full(pop.n_rocks, -1, np.int64)
    missing = 0
    for j in range(len(d_sp)):
        t = j + 2
        got = np.sort(pid[ptype == t])
        if len(got) > n_sp[j]:
            raise EngineError(f"{data.path}: LIGGGHTS holds {len(got)} particles of type {t} "
                              f"({d_sp[j] * 1e3:.4g} mm), the population only {n_sp[j]}: not this population's run")
        dd = parts["diameter_m"].to_numpy(float)[ptype == t]
        if len(dd) and np.max(np.abs(dd / d_sp[j] - 1)) > 1e-5:     # the dump prints 6 digits (%g)
            raise EngineError(f"{data.path}: type {t} has diameter {dd[0]} m, the population {d_sp[j]} m")
        ids[np.flatnonzero(inv == j)[:len(got)]] = got
        missing += int(n_sp[j] - len(got))
    if missing > max(2, MAX_MISSING_FRACTION * pop.n_rocks):
        raise EngineError(f"{data.path}: {missing} of {pop.n_rocks} rocks are missing from the settled charge; "
                          f"insertion failed or particles were lost (allowed at most "
                          f"{max(2, int(MAX_MISSING_FRACTION * pop.n_rocks))})")
    order = np.argsort(ids)
    t0, t1 = float(data.attr("t_record_start_s")), float(data.attr("t_record_end_s"))
    if not t1 > t0:
        raise EngineError(f"{data.path}: recording window [{t0}, {t1}] s is empty")
    ev = data.recorded()
    t = ev["t_start_s"].to_numpy(float)
    e = ev["energy_J_per_kg"].to_numpy(float)
    p = ev["particle_id"].to_numpy(np.int64)
    pos = np.clip(np.searchsorted(ids[order], p), 0, len(ids) - 1)
    ok = (ids[order][pos] == p) & (p >= 0) & (t >= t0) & (t < t1) & np.isfinite(e) & (e > 0)
    return SegmentEvents(order[pos[ok]], t[ok] - t0, e[ok], t1 - t0, missing)


# ------------------------------------------------------------------------------------------ S
def basic_rate(pop: Population, ev: SegmentEvents, mat: Material, t_window_s: float | None = None) -> dict:
    """S of the top size from the first segment's basic energy data (§3.4.3-3.4.4), in 1/min:

    * S_dem: the headline estimator (:mod:`pygrind.breakage.headline`): first-order slope of the
      expected survival on the segment's real record, no repetition (with weakening when the
      material has it), with its time-block jackknife interval (S_dem_ci95_per_min);
    * S_eq320: Eq. (3.20), -ln E_S(1 min) with each rock's window load extrapolated;
    * S_slope: first-order slope of E_S(t) down to 10 % on the window repeated cyclically (with
      weakening: the per-collision walk, S_slope_weak);
    * S_window: -ln E_S(t_w) / t_w at the first cycle's own duration t_w.

    All use the expected survival exp(-sum (E_k - E_0)^+ / E_b) of each rock's recorded history,
    i.e. the expectation of the seeded per-collision rule on that history.  S_compare, the number
    the grind's slope is checked against, is S_dem.  Eq. (3.20) and S_slope extrapolate each
    rock's one recorded window, while every cycle is a fresh DEM run whose histories are redrawn;
    with few effective collisions per rock in a window the extrapolation keeps the rocks that
    happened to get none as a never-breaking plateau and underestimates the rate."""
    from ..breakage.headline import headline_rate
    top = np.flatnonzero(pop.size_class == 0)
    new = -np.ones(pop.n_rocks, int)
    new[top] = np.arange(len(top))
    keep = new[ev.rock] >= 0
    r, tau, E = new[ev.rock[keep]], ev.tau_s[keep], ev.E[keep]
    o = np.lexsort((tau, r))
    h = Histories(np.arange(len(top)), pop.diameter_m[top] * 1e3, pop.mass_kg[top], np.zeros(len(top), int),
                  pop.top_mm, ev.T_s, r[o], tau[o], E[o], "grind cycle 1")
    nomat = mat.replace(gamma_D=None)
    t = time_grid_s(h, nomat, w_end=0.05)
    out = {"S_eq320_per_min": S_eq320(h, nomat), "S_slope_per_min": first_order_fit(t, survival_no_weakening(h, nomat, t)),
           "n_top_rocks": int(len(top)), "n_top_events": int(len(E)), "T_rec_s": ev.T_s}
    try:
        hr = headline_rate(h, mat, block_s=ev.T_s / 4, warn=False)
        out.update(S_dem_per_min=hr.S_per_min, S_dem_ci95_per_min=list(hr.ci95_per_min), S_dem_drift=hr.drift)
    except ValueError:     # a record too short for 3 blocks
        out["S_dem_per_min"] = None
    if t_window_s and t_window_s > 0:
        es = float(survival_no_weakening(h, nomat, [t_window_s])[0]) if not mat.weakening else \
            float(survival_collision(h, mat, [0.0, t_window_s])[-1])
        out["S_window_per_min"] = -math.log(es) / t_window_s * SECONDS_PER_MIN if es > 0 else None
        out["t_window_s"] = t_window_s
    if mat.weakening:
        out["S_slope_weak_per_min"] = first_order_fit(t, survival_collision(h, mat, t))
    out["S_compare_per_min"] = out["S_dem_per_min"] or out.get("S_window_per_min") or out["S_slope_per_min"]
    return out


# ------------------------------------------------------------------------------------------ state
def _segment_seed(base: int, cycle: int, seg: int) -> int:
    return int((base * 7919 + cycle * 104729 + seg * 1299709) % (2**31 - 2)) + 1


def _plan_record(state: GrindState, cfg: MillConfig, s: GrindSettings, top_now: float, target: float) -> float:
    """Recording window of the next segment (s), from the rate seen so far (module docstring)."""
    t = state.t_grind_s
    top0 = state.top0_kg
    if t <= 0 or top_now >= top0:
        return float(np.clip(cfg.sim.record_time_s if t <= 0 else 2 * (state.last_record_s or 1.0),
                             s.min_record_s, s.max_record_s))
    rate = math.log(top0 / top_now) / t
    need = math.log(top_now / target) / rate
    # the time to the target scatters like that to k breaks (relative sd ~ 1/sqrt(k)): few breaks
    # left (the last cycle) need a wider margin, or the cycle pays settling and stabilisation again
    k = max(1.0, (top_now - target) / (top0 / max(state.n_eff_top, 1.0)))
    return float(np.clip(s.record_margin * need * (1 + 2 / math.sqrt(k)), s.min_record_s, s.max_record_s))


def _new_state(cfg: MillConfig, s: GrindSettings) -> GrindState:
    pop = feed_population(cfg, s.material, s.x_min_mm)
    return GrindState(settings=s.to_dict(), config_toml=dump_toml(cfg, comments=False), top0_kg=pop.top_mass_kg(),
                      n_eff_top=_n_eff(pop.mass_kg[pop.size_class == 0]), population=pop,
                      curve=TopCurve([0.0], [pop.top_mass_kg()]), psd=[{"cycle": 0, "t_s": 0.0, **pop.psd()}])


def _n_eff(m: np.ndarray) -> float:
    """Effective number of rocks of a mass-weighted fraction: (sum m)^2 / sum m^2."""
    return float(m.sum() ** 2 / (m ** 2).sum()) if len(m) else 0.0


def _check_same(state: GrindState, cfg: MillConfig, s: GrindSettings, grind_dir: Path) -> None:
    if state.settings != json.loads(json.dumps(s.to_dict())):
        diff = [k for k in s.to_dict() if state.settings.get(k) != json.loads(json.dumps(s.to_dict()))[k]]
        raise UserError(f"{grind_dir} holds a grind with other settings ({', '.join(diff)}); resume it with "
                        f"the same options or choose another --out")
    if config_of_state(state).to_dict() != cfg.to_dict():     # physics only: no machine settings
        raise UserError(f"{grind_dir} holds a grind of another condition (config differs); resume it with "
                        f"the same CONFIG/--set or choose another --out")


# ------------------------------------------------------------------------------------------ driver
#: what a grind writes into its folder: its state, summary, figures and one folder per cycle
GRIND_OUTPUTS = (STATE_FILE, "summary.json", "figures", "cycle_[0-9][0-9][0-9]*", ATOMIC_PARTS)


def run_grind(cfg: MillConfig, grind_dir: str | Path, settings: GrindSettings | None = None,
              engine: Engine = liggghts_segment, log: Callable[[str], None] | None = None,
              stop_after_cycles: int | None = None, figures: bool = True, profile=None) -> GrindState:
    """Run (or resume) the cycles until the top size holds `until` of its initial mass; returns the
    final state. stop_after_cycles ends early (for staged runs); resuming continues.
    summary.json is refreshed after every cycle, the figures when the call ends.
    profile: the LiggghtsProfile of the default engine's runs (None: resolve_profile() per run);
    machine settings are not part of the state, so a grind resumes with any profile."""
    s = settings or GrindSettings()
    if profile is not None and engine is liggghts_segment:
        engine = functools.partial(liggghts_segment, profile=profile)
    if cfg.energy.mode == "off":
        raise UserError("energy.mode = 'off': grinding needs the collision energies; allowed 'default', 'reference'")
    grind_dir = claim_output_dir(grind_dir, GRIND_OUTPUTS).resolve()
    log = log or (lambda m: None)
    state = load_state(grind_dir)
    if state is None:
        state = _new_state(cfg, s)
        state.save(grind_dir)
    else:
        _check_same(state, cfg, s, grind_dir)
        log(f"resuming {grind_dir} after cycle {state.cycles_done}")
    mat = s.material
    done_now = 0
    while not state.complete:
        if stop_after_cycles is not None and done_now >= stop_after_cycles:
            break
        state = _run_cycle(state, cfg, s, mat, grind_dir, engine, log)
        done_now += 1
        state.save(grind_dir)
        write_summary(grind_dir, state, figures=False)
    write_summary(grind_dir, state, figures=figures)
    return state


def _run_cycle(state: GrindState, cfg: MillConfig, s: GrindSettings, mat: Material, grind_dir: Path,
               engine: Engine, log) -> GrindState:
    c = state.cycles_done + 1
    cdir = grind_dir / f"cycle_{c:03d}"
    cdir.mkdir(exist_ok=True)
    pop = state.population.copy()
    atomic_write_json(cdir / "population.json", {"deck_population": pop.deck_population(), **pop.to_dict()},
                      indent=1)
    top0 = state.top0_kg
    top_start = pop.top_mass_kg()
    target = max(s.cycle_fraction * top_start, s.until * top0)
    mass = pop.mass_kg
    is_top = pop.size_class == 0
    alive = np.ones(pop.n_rocks, bool)
    E0, Eb = pop.E0.copy(), pop.Eb.copy()
    t10 = np.full(pop.n_rocks, np.nan)
    t_cycle = 0.0
    curve_t, curve_m = [], []
    segs = []
    t_wall = time.perf_counter()
    outcome = None
    basic = state.basic
    for k in range(1, s.max_segments + 1):
        top_now = float(mass[alive & is_top].sum())
        rec = _plan_record(state.replace(t_grind_s=state.t_grind_s + t_cycle), cfg, s, top_now, target)
        seed = _segment_seed(cfg.sim.seed + s.seed, c, k)
        scfg = cfg.replace(sim={"record_time_s": rec, "seed": seed})
        sdir = cdir / f"seg_{k}"
        if not _segment_complete(sdir):
            if sdir.exists():
                aside = cdir / f"seg_{k}.incomplete-{time.strftime('%Y%m%d-%H%M%S')}"
                shutil.move(str(sdir), str(aside))
                log(f"cycle {c} segment {k}: incomplete run moved to {aside.name}, rerunning")
            log(f"cycle {c} segment {k}: {pop.n_rocks} rocks, record {rec:.3g} s")
            engine(scfg, pop.deck_population(), sdir)
        data = load_segment_energy(sdir)
        ev = segment_events(data, pop)
        u = np.random.default_rng([s.seed, c, k]).random(ev.n)
        outcome = decide_segment(alive, E0, Eb, mass, is_top, ev, u, mat, target)
        if k == 1:      # expected top-size rate of this cycle's own energy data over the time used
            b_c = basic_rate(pop, ev, mat, outcome.t_end_s)
            s_expected = b_c.get("S_window_per_min")
            if c == 1:
                basic = b_c
        w = outcome.walk
        newly = np.isfinite(w.t_break_s)
        t10[newly] = w.t10[newly]
        alive &= ~newly
        E0, Eb = w.E0, w.Eb
        curve_t += (state.t_grind_s + t_cycle + outcome.top_t_s).tolist()
        curve_m += outcome.top_mass_kg.tolist()
        segs.append({"dir": sdir.name, "record_time_s": rec, "T_s": ev.T_s, "seed_liggghts": seed,
                     "n_events": ev.n, "n_effective": w.n_effective, "broken": int(newly.sum()),
                     "n_missing_in_dem": ev.n_missing,
                     "reached": outcome.reached, "t_used_s": outcome.t_end_s,
                     "dem_mass_rel_diff": _dem_mass_check(data, pop)})
        t_cycle += outcome.t_end_s
        state = state.replace(last_record_s=rec)
        if outcome.reached:
            break
    broken = ~alive
    pop_state = pop.copy()
    pop_state.E0, pop_state.Eb = E0, Eb
    new_pop, regen = regenerate(pop_state, broken, t10, mat, s.progeny_family, s.progeny_method, s.fines)
    t_end = state.t_grind_s + t_cycle
    top_end = new_pop.top_mass_kg()
    rec_c = {"cycle": c, "t_start_s": state.t_grind_s, "t_end_s": t_end, "top_start_kg": top_start,
             "top_end_kg": top_end, "target_kg": target, "w_top": top_end / top0,
             "reached": bool(outcome.reached), "segments": segs, "n_rocks_before": pop.n_rocks,
             "n_rocks_after": new_pop.n_rocks, "regeneration": regen.to_dict(),
             # powder filling of the DEM charge: U scales with the rock mass the DEM holds
             "U_before": cfg.rock.filling_U * float(pop.mass_kg.sum()) / pop.charge_kg,
             "U_after": cfg.rock.filling_U * float(new_pop.mass_kg.sum()) / new_pop.charge_kg,
             "broken_by_class": np.bincount(pop.size_class[broken], minlength=pop.n_classes).tolist(),
             "mean_t10": float(np.nanmean(t10[broken])) if broken.any() else None,
             "S_cycle_per_min": (math.log(top_start / top_end) / t_cycle * SECONDS_PER_MIN
                                 if t_cycle > 0 and top_end > 0 else None),
             "S_expected_seg1_per_min": s_expected,
             "n_top_broken": int((broken & is_top).sum()), "wall_s": time.perf_counter() - t_wall}
    atomic_write_json(cdir / "cycle.json", rec_c, indent=1)
    log(f"cycle {c}: t = {t_end:.3f} s, top {top_end / top0:.3f} of initial, {regen.n_broken} broken, "
        f"{new_pop.n_rocks} rocks, fines {new_pop.fines_kg / new_pop.charge_kg:.3f}, mass error {regen.mass_error:.1e}")
    done = top_end <= s.until * top0 * (1 + 1e-12) or c >= s.max_cycles
    return state.replace(cycles_done=c, t_grind_s=t_end, population=new_pop,
                         curve=state.curve.extended(curve_t, curve_m), cycles=state.cycles + [rec_c], basic=basic,
                         psd=state.psd + [{"cycle": c, "t_s": t_end, **new_pop.psd()}],
                         status="complete" if done else "running")


def _dem_mass_check(data: EnergyData, pop: Population) -> float:
    """Relative difference of the rock mass LIGGGHTS holds (from its dump, 6 significant digits per
    particle) and the ledger's."""
    p = data.particles
    m = float(p["mass_kg"].to_numpy(float)[p["kind"].to_numpy() == 0].sum())
    led = float(pop.mass_kg.sum())
    return (m - led) / led if led > 0 else 0.0


# ------------------------------------------------------------------------------------------ report
def first_order_analysis(state: GrindState) -> dict:
    """Slope of ln(w_top) vs grinding time (through the origin, points up to w = 0.1, Eq. 2.2) and its
    comparison with S from the first cycle's basic energy data; straightness as the largest deviation
    of the cycle-end points from the line in units of the binomial scatter sqrt((1-w)/(N_eff w)), and
    its p-value against N_eff particles that break at one constant rate (first_order_scatter): the
    curve is called straight within the scatter of its particle count when p >= 0.05."""
    t = np.asarray(state.curve.t_s, float)
    m = np.asarray(state.curve.top_kg, float)
    top0 = state.top0_kg
    w = m / top0
    out: dict = {"n_points": int(len(t))}
    if len(t) < 2 or not np.any(t > 0):
        return out
    S = first_order_fit(t, w, w_floor=0.1)
    out["S_grind_per_min"] = S
    cyc = state.cycles
    n_eff = float(state.n_eff_top)
    out["n_eff_top"] = n_eff
    tw = np.array([c["t_end_s"] for c in cyc]) / SECONDS_PER_MIN
    ww = np.array([c["w_top"] for c in cyc])
    ok = ww > 0
    if n_eff and ok.any():
        # the largest deviation of the cycle ends, and whether that is more than n_eff particles
        # breaking at one constant rate would give (simulated)
        sc = first_order_scatter(t, w, tw[ok] * SECONDS_PER_MIN, n_eff, S, seed=int(state.settings["seed"]))
        out["max_abs_z_cycle_ends"] = sc["max_abs_z"]
        out["straightness"] = {"max_abs_z_95_first_order": sc["max_abs_z_95"], "p_value": sc["p_value"],
                               "n_sim": sc["n_sim"], "straight": sc["p_value"] >= 0.05}
    b = state.basic or {}
    if b.get("S_compare_per_min"):
        out["S_basic_per_min"] = b["S_compare_per_min"]
        out["S_basic_kind"] = ("S_dem" if b.get("S_dem_per_min") == b["S_compare_per_min"] else
                               "S_window" if b.get("S_window_per_min") == b["S_compare_per_min"] else "S_slope")
        if b.get("S_dem_ci95_per_min") and out["S_basic_kind"] == "S_dem":
            out["S_basic_ci95_per_min"] = b["S_dem_ci95_per_min"]
        out["S_ratio_grind_over_basic"] = S / b["S_compare_per_min"]
    out["top_mass_initial_kg"] = top0
    return out


def write_summary(grind_dir: Path, state: GrindState, figures: bool = True) -> dict:
    """summary.json (+ figures) of a grind folder from its state."""
    pop = state.population
    fo = first_order_analysis(state)
    summary = {"status": state.status, "cycles_done": state.cycles_done, "t_grind_s": state.t_grind_s,
               "w_top": pop.top_mass_kg() / state.top0_kg, "settings": state.settings,
               "first_order": fo, "basic_energy_data": state.basic,
               "mass_balance": {"charge_kg": pop.charge_kg, "dem_rock_kg": float(pop.mass_kg.sum()),
                                "pending_kg": float(pop.pending_kg.sum()), "fines_kg": pop.fines_kg,
                                "max_abs_rel_error": max([abs(c["regeneration"]["mass_error"])
                                                          for c in state.cycles] or [0.0])},
               "cycles": [{k: v for k, v in c.items()} for c in state.cycles],
               "psd_after_cycle": state.psd}
    if figures:
        fig_dir = safe_subdir(grind_dir, "figures")
        try:
            made = render(fig_dir, grind_panels(grind_dir, state, fo))
            summary["figures"] = [str(Path(f).relative_to(grind_dir)) for f in made]
        except Exception as e:  # noqa: BLE001 - a figure must never lose the summary
            summary["figures_error"] = repr(e)
    atomic_write_json(Path(grind_dir) / "summary.json", summary, indent=1)
    return summary


def grind_panels(grind_dir: Path, state: GrindState, fo: dict) -> list:
    """The figures of a grind folder (pygrind.grind.plots): first-order plot, size distributions,
    the regeneration ledger (after a cycle), the cycles' last snapshots (when there are any)."""
    panels = [first_order_panel(state, fo), psd_panel(state)]
    if state.cycles:
        panels.append(regeneration_panel(state))
    snaps = last_frames(grind_dir, state)
    if snaps:
        panels.append(snapshots_panel(snaps, config_of_state(state).mill.diameter_mm * 1e-3 / 2))
    return panels


@dataclass
class GrindResult:
    """A grind folder's result (``pygrind grind``, :func:`pygrind.api.grind`): its state and the
    summary written to summary.json. `table` has a row per cycle; `report()` is what the command
    prints; `save()` rewrites summary.json and the figures; `plot()` draws the figures."""
    folder: Path
    state: GrindState
    summary: dict

    @property
    def table(self):
        """One row per cycle: its end time (s), top size left, rocks before and after, S of the cycle."""
        return pd.DataFrame([{k: c.get(k) for k in ("cycle", "t_end_s", "w_top", "n_rocks_before", "n_rocks_after",
                                                    "S_cycle_per_min")} for c in self.state.cycles])

    def save(self) -> dict:
        self.summary = write_summary(self.folder, self.state)
        return self.summary

    def plot(self, target=None):
        return render(target, grind_panels(self.folder, self.state, first_order_analysis(self.state)))

    def compare(self, others: dict, target) -> list:
        """first_order_compare.png of this grind and others (label -> GrindResult) into target."""
        curves = {self.folder.name: (self.state, first_order_analysis(self.state))}
        curves.update({k: (o.state, first_order_analysis(o.state)) for k, o in others.items()})
        return render(target, [compare_panel(curves)])

    def report(self) -> str:
        s = self.summary
        fo = s.get("first_order", {})
        mb = s["mass_balance"]
        lines = [f"grind folder: {self.folder}; status {s['status']}, {s['cycles_done']} cycles, grinding time "
                 f"{s['t_grind_s']:.3f} s, top size at {s['w_top']:.3f} of its initial mass",
                 f"mass balance: charge {mb['charge_kg']:.6g} kg = DEM {mb['dem_rock_kg']:.6g} + pending "
                 f"{mb['pending_kg']:.3g} + fines {mb['fines_kg']:.6g}; worst regeneration error "
                 f"{mb['max_abs_rel_error']:.1e}"]
        if "S_grind_per_min" in fo:
            line = f"first-order slope S = {fo['S_grind_per_min']:.4g} /min"
            if "S_basic_per_min" in fo:
                line += (f"; S from the basic energy data (cycle 1) = {fo['S_basic_per_min']:.4g} /min, "
                         f"ratio {fo['S_ratio_grind_over_basic']:.3f}")
            lines.append(line)
        st = fo.get("straightness")
        if st:
            lines.append(f"straightness: cycle ends deviate from the line by up to {fo['max_abs_z_cycle_ends']:.2f} "
                         f"sigma; {fo['n_eff_top']:.0f} particles at one rate give up to "
                         f"{st['max_abs_z_95_first_order']:.2f} (95 %), p = {st['p_value']:.3f}: "
                         f"{'straight' if st['straight'] else 'bent'} within their scatter")
        return "\n".join(lines)


def open_grind(grind_dir) -> GrindResult:
    """The result of an existing grind folder, its summary rewritten from its state; UserError if it
    holds no state.json (not a grind folder)."""
    grind_dir = Path(grind_dir)
    state = load_state(grind_dir)
    if state is None:
        raise UserError(f"{grind_dir}: no state.json there (not a grind folder)")
    return GrindResult(grind_dir, state, write_summary(grind_dir, state))


def config_of_state(state: GrindState) -> MillConfig:
    import tomllib
    return from_dict(tomllib.loads(state.config_toml))
