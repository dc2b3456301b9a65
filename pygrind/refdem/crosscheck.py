"""`pygrind crosscheck`: the same small mill in LIGGGHTS and in the reduced numpy DEM, side by side.

Both runs write the common run-folder outputs (series.csv, post/particles.dump, energy.h5), so every
metric comes from the same functions (`pygrind.refdem.metrics.run_metrics`) and S from the same
breakage code (`pygrind.breakage`, Eq. 3.20, base material xE0 = 2 J mm/kg, E_b = 8.1 J/kg, no
weakening). The table gives LIGGGHTS / numpy ratios; the goal is 0.85-1.15 for each.

The default condition is chosen so the numpy DEM finishes in a few minutes: the base mill with a
coarse two-size feed (9.44 mm top size), 0.5 s settling, 1 s stabilization, 1 s recording. Both
engines turn the same settled bed: the numpy DEM starts from the LIGGGHTS run's post/initial.dump
(settled on its own, the numpy lattice insertion leaves rocks above the balls).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..config import MillConfig, load_config
from ..fileio import atomic_write_json, atomic_write_text

#: overrides that make the base mill a small, quick cross-check condition
QUICK = ["name=crosscheck", "rock.top_size_mm=9.44", "rock.n_sizes=2", "sim.settle_time_s=0.5",
         "sim.stabilization_time_s=1.0", "sim.record_time_s=1.0", "sim.snapshot_interval_s=0.05"]
#: LIGGGHTS ranks of the cross-check run unless --np (or an explicit profile) says otherwise
CROSSCHECK_RANKS = 1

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


def crosscheck_config(path: str | Path | None = None, overrides: list[str] | None = None) -> MillConfig:
    return load_config(path, QUICK + list(overrides or []))


def top_class_S(run_dir: Path, xE0: float = 2.0, Eb: float = 8.1) -> float:
    """Headline S (1/min) of the top size class for the base material: the DEM's own breakage on the
    real record (:func:`pygrind.breakage.direct.S_dem`)."""
    from ..breakage.direct import S_dem
    from ..breakage.histories import load_histories
    from ..breakage.params import Material
    h = load_histories(run_dir)
    return float(S_dem(h.of_class(0), Material(xE0_Jmm_per_kg=xE0, Eb_J_per_kg=Eb)))


def compare(liggghts_dir: Path, numpy_dir: Path) -> dict:
    from .metrics import run_metrics
    a, b = run_metrics(liggghts_dir), run_metrics(numpy_dir)
    a["S_per_min"], b["S_per_min"] = top_class_S(liggghts_dir), top_class_S(numpy_dir)
    rows = []
    for key, label in ROWS:
        la, nb = a.get(key, math.nan), b.get(key, math.nan)
        ratio = la / nb if nb not in (0, 0.0) and np.isfinite(nb) else math.nan
        rows.append({"metric": key, "label": label, "liggghts": la, "numpy": nb, "ratio": ratio,
                     "within_0.85_1.15": bool(0.85 <= ratio <= 1.15) if np.isfinite(ratio) else False})
    return {"rows": rows, "liggghts_dir": str(liggghts_dir), "numpy_dir": str(numpy_dir)}


def format_table(result: dict) -> str:
    lines = [f"{'metric':<32} {'LIGGGHTS':>12} {'numpy DEM':>12} {'ratio':>7}"]
    for r in result["rows"]:
        flag = "" if r["within_0.85_1.15"] else "  <- outside 0.85-1.15"
        lines.append(f"{r['label']:<32} {r['liggghts']:12.4g} {r['numpy']:12.4g} {r['ratio']:7.3f}{flag}")
    return "\n".join(lines)


def plot_spectra(liggghts_dir: Path, numpy_dir: Path, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..energy.analysis import energy_spectrum, log_edges
    from ..energy.store import load_energy
    edges = log_edges(1e-3, 30.0, 8)
    fig, ax = plt.subplots(figsize=(6, 4))
    for d, label in ((liggghts_dir, "LIGGGHTS (reconstructed)"), (numpy_dir, "numpy DEM (exact)")):
        sp = energy_spectrum(load_energy(d), 0, edges=edges)
        ok = sp.counts > 0
        ax.loglog(sp.centers_J_per_kg[ok], sp.frequency_per_particle_s[ok], "o-", ms=3, label=label)
    ax.set_xlabel("collision energy (J/kg)")
    ax.set_ylabel("collisions per particle per s")
    ax.set_title("Top size class collision energy spectra (cf. Fig. 3.7)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_crosscheck(cfg: MillConfig, out_dir: str | Path, progress: bool | None = None, profile=None) -> dict:
    """Run both engines into out_dir/liggghts and out_dir/numpy (reusing finished runs), compare.
    profile: the LiggghtsProfile of the LIGGGHTS run (None: resolve_profile() on CROSSCHECK_RANKS
    ranks); progress (None: the profile's) applies to both engines."""
    from ..engine.results import run_status
    from ..engine.runner import run_condition
    from .run import particles_from_dump, run_refdem
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if profile is None:
        from ..engine.profile import resolve_profile
        profile = resolve_profile(n_ranks=CROSSCHECK_RANKS)
    profile = profile.with_(progress=progress)
    progress = profile.progress
    lig, nump = out / "liggghts", out / "numpy"
    if run_status(lig, require_energy=True) != "complete":
        run_condition(cfg, lig, profile=profile)
    if run_status(nump, require_energy=True) != "complete":
        # the same settled bed in both engines: the numpy DEM starts turning LIGGGHTS' (its own
        # lattice insertion leaves rocks and balls unmixed, which 1-2 s of rotation does not undo)
        run_refdem(cfg, nump, progress=progress, settled=particles_from_dump(lig / "post" / "initial.dump"))
    res = compare(lig, nump)
    res["figure"] = str(plot_spectra(lig, nump, out / "spectra.png"))
    atomic_write_json(out / "crosscheck.json", res, default=float)
    atomic_write_text(out / "crosscheck.txt", format_table(res) + "\n")
    return res


def cmd_crosscheck(args) -> int:
    from ..cli import profile_from_args
    cfg = crosscheck_config(args.config, args.set)
    res = run_crosscheck(cfg, args.out, profile=profile_from_args(args, n_ranks=CROSSCHECK_RANKS))
    print(format_table(res))
    print(f"wrote {Path(args.out) / 'crosscheck.json'}, {res['figure']}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("crosscheck", help="run LIGGGHTS and the numpy reference DEM on a small condition "
                       "and compare power, charge angles, speeds, collision statistics and S")
    from ..engine.commands import add_config_args
    add_config_args(p, "condition TOML (default: base mill with a coarse feed; --set applies after)")
    p.add_argument("--out", default="runs/crosscheck", help="folder for both runs and the table")
    from ..cli import add_profile_args
    add_profile_args(p, np_help=f"MPI ranks of the LIGGGHTS run (default {CROSSCHECK_RANKS})")
    p.set_defaults(func=cmd_crosscheck)
