"""`pygrind crosscheck`: the same small mill in LIGGGHTS and in the reduced numpy DEM, side by side.

Both runs write the common run-folder outputs (series.csv, post/particles.dump, energy.h5), so every
metric comes from the same functions (`pygrind.refdem.metrics`) and S from the same breakage code
(`pygrind.breakage.headline.S_dem`, base material xE0 = 2 J mm/kg, E_b = 8.1 J/kg, no weakening).
The table gives LIGGGHTS / numpy ratios; the goal is 0.85-1.15 for each.

Each ratio carries a 95 % interval from per-block values (blocks of about one drum revolution,
:func:`pygrind.refdem.metrics.block_metrics`) and a verdict, "agrees", "disagrees" or
"inconclusive" with the record that would decide it (:mod:`pygrind.refdem.ratio_intervals`).
crosscheck.json keeps the per-block values of both runs: ``--from DIR`` recomputes the table from
it without running either engine.

The condition: the base mill with a coarse two-size feed (9.44 mm top size), 0.5 s settling, 1 s
stabilization and a record of DEFAULT_RECORD_S (``--quick``: QUICK_RECORD_S, a smoke test).  Both
engines turn the same settled bed: the numpy DEM starts from the LIGGGHTS run's post/initial.dump.
On a machine with 2 cores or more the numpy DEM runs as a child process beside LIGGGHTS' rotation
(``pygrind refdem --settled``, its output in numpy.log), from the moment the bed has settled;
``--sequential`` runs it after LIGGGHTS instead.  Why the shared bed: docs/validation.md (design
measurements)."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import t as student_t

from ..breakage.headline import S_dem, jackknife_interval, jackknife_S
from ..breakage.histories import load_histories
from ..breakage.params import Material
from ..config import MillConfig, dump_toml, load_config
from ..energy.analysis import energy_spectrum, log_edges, record_run_energy
from ..energy.store import load_energy
from ..engine.runner import run_condition
from ..errors import EngineError, UserError
from ..figures import render
from ..fileio import (ATOMIC_PARTS, atomic_write_json, atomic_write_text, claim_output_dir, read_json_object,
                      safe_open_for_write)
from ..runfolder import clear_run_dir, run_status, wall_time_s
from ..signals import child_setup
from ..validation import clip
from .metrics import MIN_SNAPSHOTS_PER_BLOCK, block_metrics, run_config
from .ratio_intervals import (BAND, N_BOOT, SEED, VERDICTS, Band, bootstrap_ratio_interval, bootstrap_weights,
                              half_width_rel, jackknife_ratio_interval, jackknife_se_rel, n_blocks_for,
                              poisson_ratio_interval, ratio_of_sums, record_needed_s, replicates, verdict)
from .run import particles_from_dump, run_refdem

#: overrides that make the base mill a small cross-check condition (the record length is set below)
CONDITION = ["name=crosscheck", "rock.top_size_mm=9.44", "rock.n_sizes=2", "sim.settle_time_s=0.5",
             "sim.stabilization_time_s=1.0", "sim.snapshot_interval_s=0.05"]
#: the default record (s): the one at which the bulk rows (power, angles, speeds, collision rates,
#: tangential shares) are decided; the tail rows (rare strong collisions, S) need longer records and
#: their notes say how long (docs/validation.md gives the table and what it cost)
DEFAULT_RECORD_S = 6.0
#: --quick: a smoke-test record; its rows come out mostly inconclusive
QUICK_RECORD_S = 1.0
DEFAULT = CONDITION + [f"sim.record_time_s={DEFAULT_RECORD_S:g}"]
QUICK = CONDITION + [f"sim.record_time_s={QUICK_RECORD_S:g}"]
#: LIGGGHTS ranks of the cross-check run unless --np (or an explicit profile) says otherwise
CROSSCHECK_RANKS = 1
#: what the cross-check writes into its folder: the two run folders, the table, the figure, the
#: numpy DEM's condition and log
CROSSCHECK_OUTPUTS = ("liggghts", "numpy", "crosscheck.json", "crosscheck.txt", "spectra.png", "numpy.log",
                      "numpy-condition.toml", ATOMIC_PARTS)
#: rows computed from snapshots (they need MIN_SNAPSHOTS_PER_BLOCK snapshots in every block)
SNAPSHOT_ROWS = ("shoulder_deg", "toe_deg", "rocks_next_to_balls")

ROWS = [("power_W", "mill power draw (W)"), ("shoulder_deg", "charge shoulder angle (deg)"),
        ("toe_deg", "charge toe angle (deg)"), ("ball_speed_m_s", "mean ball speed (m/s)"),
        ("rock_speed_m_s", "mean rock speed (m/s)"), ("rocks_next_to_balls", "rocks next to a ball (-)"),
        ("rate_per_rock_per_s", "collisions per rock per s"),
        ("n_above_0.1_J_per_kg", "collisions > 0.1 J/kg"), ("n_above_1_J_per_kg", "collisions > 1 J/kg"),
        ("n_above_3_J_per_kg", "collisions > 3 J/kg"),
        ("tangential_share_rock", "tangential share, rock-rock"),
        ("tangential_share_ball", "tangential share, ball-rock"),
        ("tangential_share_wall", "tangential share, rock-wall"),
        ("S_per_min", "S of the top size class (1/min)")]


def crosscheck_config(path: str | Path | None = None, overrides: list[str] | None = None,
                      quick: bool = False) -> MillConfig:
    """The cross-check condition (DEFAULT, or QUICK's smoke-test record) with path and overrides applied."""
    return load_config(path, (QUICK if quick else DEFAULT) + list(overrides or []))


def _material(xE0: float = 2.0, Eb: float = 8.1):
    return Material(xE0_Jmm_per_kg=xE0, Eb_J_per_kg=Eb)


def top_class_S(run_dir: Path, xE0: float = 2.0, Eb: float = 8.1) -> float:
    """Headline S (1/min) of the top size class for the base material: the DEM's own breakage on the
    real record (:func:`pygrind.breakage.headline.S_dem`)."""
    return float(S_dem(load_histories(run_dir).of_class(0), _material(xE0, Eb)))


def top_class_S_blocks(run_dir: Path, block_s: float, xE0: float = 2.0, Eb: float = 8.1) -> dict:
    """Headline S (1/min) of the top size class on the record cut to whole blocks of block_s and its
    delete-one-block values (:func:`pygrind.breakage.headline.jackknife_S`), JSON-ready."""
    S, loo, nb = jackknife_S(load_histories(run_dir).of_class(0), _material(xE0, Eb), block_s)
    return {"S_per_min": float(S), "loo_per_min": [float(v) for v in loo], "n_blocks": int(nb),
            "block_s": float(block_s)}


def run_blocks(run_dir: Path) -> dict:
    """One run's per-block metrics (:func:`pygrind.refdem.metrics.block_metrics`) and its top-class S
    with the delete-one-block values, on the same blocks: what crosscheck.json keeps per run."""
    b = block_metrics(run_dir)
    b["S"] = top_class_S_blocks(run_dir, b["block_s"])
    return b


def _width(ci) -> float:
    return ci[1] - ci[0] if ci is not None and all(math.isfinite(v) for v in ci) else math.inf


def _row(key: str, label: str, va: float, vb: float, ci, method: str, a: dict, band: Band,
         note: str = "") -> dict:
    """A table row: values, ratio, interval, verdict and (undecided rows) the record that would decide
    it (a: the LIGGGHTS run's block data: record, blocks, revolution)."""
    ratio = va / vb if vb != 0 and math.isfinite(vb) and math.isfinite(va) else math.nan
    lo, hi = (math.nan, math.nan) if ci is None else (float(ci[0]), float(ci[1]))
    v = verdict(ratio, lo, hi, band)
    if v == "inconclusive" and not note:
        need = record_needed_s(a["record_s"], ratio, lo, hi, band, a["n_blocks"], a.get("revolution_s"),
                               student=method != "Poisson")
        if math.isfinite(need):
            note = f"needs ~{need:.2g} s of record" if need < 10 else f"needs ~{need:.0f} s of record"
        elif math.isfinite(half_width_rel(ratio, lo, hi)):
            note = "ratio on the band edge: no record decides it"
        else:
            note = "too few events or snapshots for an interval"
    return {"metric": key, "label": label, "liggghts": va, "numpy": vb, "ratio": ratio, "ci95": [lo, hi],
            "half_width_rel": half_width_rel(ratio, lo, hi), "interval_method": method, "verdict": v,
            "note": note}


def metric_row(key: str, label: str, a: dict, b: dict, wa: np.ndarray, wb: np.ndarray,
               band: Band = BAND) -> dict:
    """The row of one block metric: whole-record values, the block-bootstrap interval of the ratio
    (resample weights wa, wb of the two runs), for counts and rates also the Poisson one (the wider
    is used), and the verdict."""
    ma, mb = a["metrics"][key], b["metrics"][key]
    va, vb = ratio_of_sums(ma["num"], ma["den"]), ratio_of_sums(mb["num"], mb["den"])
    n = min(a["n_blocks"], b["n_blocks"])
    boot = bootstrap_ratio_interval(replicates(ma["num"], ma["den"], wa), replicates(mb["num"], mb["den"], wb), n)
    ci, method, pois, note = boot, "block bootstrap", None, ""
    if ma["kind"] in ("count", "rate"):
        pois = poisson_ratio_interval(sum(ma["num"]), sum(ma["den"]), sum(mb["num"]), sum(mb["den"]))
        if _width(pois) > _width(boot) or not math.isfinite(_width(boot)):
            ci, method = pois, "Poisson"
    few = min(min(a["n_snapshots"]), min(b["n_snapshots"]))
    if key in SNAPSHOT_ROWS and few < MIN_SNAPSHOTS_PER_BLOCK:
        ci, method = None, "block bootstrap"
        note = (f"{few} snapshot(s) in a block, {MIN_SNAPSHOTS_PER_BLOCK} needed: lower "
                f"sim.snapshot_interval_s")
    row = _row(key, label, va, vb, ci, method, a, band, note)
    row["ci95_bootstrap"] = list(boot)
    row["ci95_poisson"] = None if pois is None else list(pois)
    return row


def S_row(a: dict, b: dict, band: Band = BAND) -> dict:
    """The S row: headline S of each run, the ratio's interval from the two jackknives."""
    sa, sb = a["S"], b["S"]
    ci = jackknife_ratio_interval(sa["S_per_min"], sa["loo_per_min"], sb["S_per_min"], sb["loo_per_min"])
    return _row("S_per_min", dict(ROWS)["S_per_min"], sa["S_per_min"], sb["S_per_min"], ci,
                "jackknife", a, band)


def table_from_blocks(a: dict, b: dict, band: Band = BAND, seed: int = SEED) -> list[dict]:
    """Every row of the table from the two runs' saved block data (:func:`run_blocks`)."""
    ra, rb = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    wa, wb = bootstrap_weights(a["n_blocks"], N_BOOT, ra), bootstrap_weights(b["n_blocks"], N_BOOT, rb)
    return [S_row(a, b, band) if key == "S_per_min" else metric_row(key, label, a, b, wa, wb, band)
            for key, label in ROWS]


def summary_of(rows: list[dict], a: dict, band: Band = BAND) -> dict:
    counts = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    return {**counts, "n_rows": len(rows), "record_s": a["record_s"], "n_blocks": a["n_blocks"],
            "block_s": a["block_s"], "band": [band.low, band.high],
            "max_half_width_rel": band.max_half_width_rel}


def result_from_blocks(blocks: dict, band: Band = BAND) -> dict:
    """The cross-check result (rows, summary, the block data) from {"liggghts": ..., "numpy": ...}."""
    rows = table_from_blocks(blocks["liggghts"], blocks["numpy"], band)
    return {"rows": rows, "summary": summary_of(rows, blocks["liggghts"], band), "blocks": blocks}


def compare(liggghts_dir: Path, numpy_dir: Path, band: Band = BAND) -> dict:
    """The cross-check of two finished run folders of the same condition."""
    res = result_from_blocks({"liggghts": run_blocks(Path(liggghts_dir)), "numpy": run_blocks(Path(numpy_dir))},
                             band)
    return {**res, "liggghts_dir": str(liggghts_dir), "numpy_dir": str(numpy_dir)}


def projected_half_widths(run: dict, record_s: float) -> dict[str, float]:
    """Relative 95 % half-width each row's ratio would have on a record of record_s, projected from
    one run's block data (either engine) alone: the ratio of two like runs has sqrt(2) times one run's
    relative standard error (:func:`~pygrind.refdem.ratio_intervals.jackknife_se_rel`; S: its
    delete-one-block jackknife), shrinking as 1/sqrt(record), times Student's t of the new block
    count; counts and rates at least the Poisson 1.96 sqrt(2 / N)."""
    shrink = math.sqrt(run["record_s"] / record_s)
    q = float(student_t.ppf(0.975, n_blocks_for(record_s, run.get("revolution_s")) - 1))
    out = {}
    for key, _ in ROWS:
        if key == "S_per_min":
            S = run["S"]["S_per_min"]
            se = jackknife_interval(S, np.asarray(run["S"]["loo_per_min"]))[2] / S if S > 0 else math.inf
        else:
            m = run["metrics"][key]
            se = jackknife_se_rel(m["num"], m["den"])
        hw = q * math.sqrt(2.0) * se * shrink
        if key != "S_per_min" and run["metrics"][key]["kind"] in ("count", "rate"):
            n = sum(run["metrics"][key]["num"]) * record_s / run["record_s"]
            hw = max(hw, 1.96 * math.sqrt(2.0 / n) if n > 0 else math.inf)
        out[key] = hw
    return out


def format_table(result: dict) -> str:
    """The table (ratio, 95 % interval, how it was formed, verdict, note) and a summary line."""
    lines = [f"{'metric':<32} {'LIGGGHTS':>10} {'numpy DEM':>10} {'ratio':>6}  {'95 % interval':<15} "
             f"{'interval':<15} {'verdict':<12} note"]
    for r in result["rows"]:
        lo, hi = r["ci95"]
        ci = f"[{lo:.3f}, {hi:.3f}]" if math.isfinite(lo) and math.isfinite(hi) else "-"
        lines.append(f"{r['label']:<32} {r['liggghts']:10.4g} {r['numpy']:10.4g} {r['ratio']:6.3f}  {ci:<15} "
                     f"{r['interval_method']:<15} {r['verdict']:<12} {r['note']}".rstrip())
    s = result["summary"]
    lines.append(f"{s['agrees']} agree, {s['disagrees']} disagree, {s['inconclusive']} inconclusive of "
                 f"{s['n_rows']} (band {s['band'][0]:g}-{s['band'][1]:g}; decided when the 95 % interval's "
                 f"half-width <= {s['max_half_width_rel']:.0%} of the ratio); record {s['record_s']:.3g} s "
                 f"per engine in {s['n_blocks']} blocks of {s['block_s']:.3g} s")
    return "\n".join(lines)


def recompute(out_dir: str | Path, band: Band = BAND) -> CrosscheckResult:
    """The result from a saved out_dir/crosscheck.json without rerunning either engine (its block
    data; a file without them is recomputed from the two run folders it names)."""
    if not isinstance(out_dir, (str, Path)):
        raise UserError(f"from_dir: the path of a cross-check folder, not {type(out_dir).__name__}")
    p = Path(out_dir) / "crosscheck.json"
    if not p.exists() and not p.is_symlink():
        raise UserError(f"from_dir = {out_dir}: no crosscheck.json there")
    saved = read_json_object(p, "cross-check record")
    if "blocks" not in saved:
        dirs = [saved.get(k) for k in ("liggghts_dir", "numpy_dir")]
        if not all(isinstance(d, str) and d for d in dirs):
            raise UserError(f"{p}: not a cross-check record (no 'blocks', no 'liggghts_dir' and 'numpy_dir')")
        return CrosscheckResult(compare(Path(dirs[0]), Path(dirs[1]), band))
    try:
        result = result_from_blocks(saved["blocks"], band)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        raise UserError(f"{p}: 'blocks' is not the cross-check's per-block record ({type(e).__name__}: "
                        f"{clip(str(e))})") from None
    return CrosscheckResult({**result, **{k: saved[k] for k in ("liggghts_dir", "numpy_dir", "figure", "wall_time_s")
                                          if k in saved}})


def spectra_panel(liggghts_dir: Path, numpy_dir: Path):
    """spectra.png: the top size class's collision energy spectra of both engines (cf. Fig. 3.7)."""
    edges = log_edges(1e-3, 30.0, 8)
    spectra = [(energy_spectrum(load_energy(d), 0, edges=edges), label)
               for d, label in ((liggghts_dir, "LIGGGHTS (reconstructed)"), (numpy_dir, "numpy DEM (exact)"))]

    def draw(ax):
        for sp, label in spectra:
            ok = sp.counts > 0
            ax.loglog(sp.centers_J_per_kg[ok], sp.frequency_per_particle_s[ok], "o-", ms=3, label=label)
        ax.set_xlabel("collision energy (J/kg)")
        ax.set_ylabel("collisions per particle per s")
        ax.set_title("Top size class collision energy spectra (cf. Fig. 3.7)")
        ax.legend()
    return ("spectra.png", (6, 4), 1, draw)


@dataclass
class CrosscheckResult:
    """The cross-check of the two engines (``pygrind crosscheck``, :func:`pygrind.api.crosscheck`):
    `result` is crosscheck.json's content (rows with ratio, 95 % interval, verdict and note; the
    summary; every metric per block of both runs; wall times). `table` has a row per metric;
    `report()` is the printed table; `save(folder)` writes crosscheck.json and crosscheck.txt;
    `plot(target)` draws the spectra of both runs (their folders must still exist)."""
    result: dict

    @property
    def table(self) -> pd.DataFrame:
        rows = pd.DataFrame(self.result["rows"])
        lo_hi = pd.DataFrame(rows.pop("ci95").tolist(), columns=["ci95_low", "ci95_high"])
        return pd.concat([rows, lo_hi], axis=1).set_index("metric")

    @property
    def summary(self) -> dict:
        return self.result["summary"]

    def report(self) -> str:
        return format_table(self.result)

    def save(self, folder) -> list[Path]:
        folder = Path(folder)
        return [atomic_write_json(folder / "crosscheck.json", self.result, default=float),
                atomic_write_text(folder / "crosscheck.txt", self.report() + "\n")]

    def plot(self, target=None):
        return render(target, [spectra_panel(Path(self.result["liggghts_dir"]), Path(self.result["numpy_dir"]))])


def _check_same_condition(run_dir: Path, cfg: MillConfig) -> None:
    """A finished run folder is reused only for the same condition (a quick record is not a default one)."""
    if run_config(run_dir) != cfg:
        raise UserError(f"{run_dir} holds a finished run of another condition (e.g. another record "
                        f"length); give another --out or remove it")


class _NumpyChild:
    """The numpy DEM of the cross-check as a child process (`pygrind refdem --settled`), started from
    the LIGGGHTS run's settled bed as soon as it exists, so it turns while LIGGGHTS does; its output
    goes to out/numpy.log."""

    def __init__(self, cfg: MillConfig, out: Path, nump: Path):
        self.cfg, self.out, self.nump = cfg, out, nump
        self.proc: subprocess.Popen | None = None
        self.log = out / "numpy.log"

    def start(self, lig: Path) -> None:
        cond = self.out / "numpy-condition.toml"
        atomic_write_text(cond, dump_toml(self.cfg))
        clear_run_dir(self.nump)            # an unfinished numpy run of its own is redone
        cmd = [sys.executable, "-m", "pygrind", "refdem", str(cond), "--out", str(self.nump), "--settled",
               str(lig / "post" / "initial.dump"), "--no-progress"]
        with safe_open_for_write(self.log, text=False) as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                         preexec_fn=child_setup(signal.SIGINT))

    def wait(self) -> None:
        """Wait for the child; EngineError (with the log's last lines) if it failed."""
        if self.proc is None:
            return
        rc = self.proc.wait()
        if rc != 0:
            tail = self.log.read_text(errors="replace").strip().splitlines()[-3:] if self.log.exists() else []
            raise EngineError(f"the numpy DEM stopped with exit code {rc}: {' / '.join(tail)} (see {self.log})")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def run_crosscheck(cfg: MillConfig, out_dir: str | Path, progress: bool | None = None, profile=None,
                   concurrent: bool | None = None) -> CrosscheckResult:
    """Run both engines into out_dir/liggghts and out_dir/numpy (reusing finished runs of the same
    condition), compare, and write crosscheck.json (with every metric per block of both runs),
    crosscheck.txt and spectra.png.  profile: the LiggghtsProfile of the LIGGGHTS run (None:
    resolve_profile() on CROSSCHECK_RANKS ranks); progress (None: the profile's) applies to the
    LIGGGHTS run (and to the numpy DEM when it runs alone).
    concurrent (None: when the machine has 2 cores or more): the numpy DEM runs as a child process
    from the moment LIGGGHTS' bed has settled, beside LIGGGHTS' rotation, instead of after it."""
    out = claim_output_dir(out_dir, CROSSCHECK_OUTPUTS)
    if profile is None:
        from ..engine.profile import resolve_profile
        profile = resolve_profile(n_ranks=CROSSCHECK_RANKS)
    profile = profile.with_(progress=progress)
    progress = profile.progress
    if concurrent is None:
        concurrent = (os.cpu_count() or 1) >= 2
    lig, nump = out / "liggghts", out / "numpy"
    t0 = time.perf_counter()
    numpy_done = run_status(nump, require_energy=True) == "complete"
    if numpy_done:
        _check_same_condition(nump, cfg)
    child = _NumpyChild(cfg, out, nump) if concurrent and not numpy_done else None
    try:
        if run_status(lig, require_energy=True) != "complete":   # an unfinished run of its own is redone
            run_condition(cfg, lig, profile=profile, overwrite=True, on_recorded=lambda run: record_run_energy(run.run_dir),
                          on_settled=child.start if child is not None else None)
        else:
            _check_same_condition(lig, cfg)
        if child is not None and child.proc is not None:
            child.wait()
        elif not numpy_done:
            # the same settled bed in both engines: the numpy DEM starts turning LIGGGHTS' (its own
            # lattice insertion leaves rocks and balls unmixed, which 1-2 s of rotation does not undo)
            clear_run_dir(nump)
            run_refdem(cfg, nump, progress=progress, settled=particles_from_dump(lig / "post" / "initial.dump"))
    finally:
        if child is not None:
            child.stop()
    res = CrosscheckResult(compare(lig, nump))
    res.result["figure"] = res.plot(out)[0]
    res.result["wall_time_s"] = {**_wall_times(lig, nump), "crosscheck": time.perf_counter() - t0,
                                 "concurrent": bool(child is not None)}
    res.save(out)
    return res


def _wall_times(lig: Path, nump: Path) -> dict:
    """Wall time (s) of each engine's run, from the summaries (0 where a summary cannot be read)."""
    out = {}
    for name, d in (("liggghts", lig), ("numpy", nump)):
        try:
            out[name] = wall_time_s(read_json_object(d / "summary.json", "run summary"))
        except (OSError, UserError):
            out[name] = 0.0
    return out
