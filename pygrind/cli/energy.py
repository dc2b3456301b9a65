"""CLI: `pygrind energy RUN_DIR` prints the collision-energy summary of a run and writes its figures
into RUN_DIR/figures/ (energy_spectrum.png as Fig. 3.7, particle_mean_energy.png as Fig. 3.17).

Register with `pygrind.cli.energy.register(subparsers)`.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..fileio import atomic_write_json
from ..energy.analysis import energy_spectrum, log_edges, particle_mean_energy, run_energy_balance, summary
from ..energy.store import EnergyDataError, load_energy


#: event columns the summary and figures read (energy loads only these)
SUMMARY_EVENT_COLUMNS = ("particle_id", "partner_kind", "t_start_s", "energy_J", "energy_J_per_kg", "stabilized",
                         "open_at_end")


def plot_spectrum(data, path: Path, size_class: int = 0) -> Path:
    """Fig. 3.7 style: collision frequency per particle per second vs mass-specific energy, log-log."""
    from ..figures import new_axes, save
    sp = energy_spectrum(data, size_class)
    fig, ax = new_axes((5.5, 4))
    ok = sp.counts > 0
    ax.loglog(sp.centers_J_per_kg[ok], sp.frequency_per_particle_s[ok], "o-", ms=3)
    d = data.rocks()
    dia = d["diameter_m"].to_numpy()[d["size_class"].to_numpy() == size_class][0] * 1e3
    ax.set_xlabel("mass-specific collision energy (J/kg)")
    ax.set_ylabel("collisions per particle per second in bin (1/s)")
    ax.set_title(f"collision energy spectrum, size class {size_class} ({dia:.3g} mm)")
    ax.grid(True, which="both", alpha=0.3)
    return save(fig, path)


def plot_mean_energy(data, path: Path) -> Path:
    """Fig. 3.17 style: number of rocks per (log) class of their average collision energy."""
    from ..figures import new_axes, save
    pm = particle_mean_energy(data)
    fig, ax = new_axes((5.5, 4))
    m = pm["mean_J_per_kg"].to_numpy()
    m = m[np.isfinite(m) & (m > 0)]
    if len(m):
        edges = log_edges(m.min(), m.max(), 10)
        for sc in sorted(pm["size_class"].unique()):
            v = pm["mean_J_per_kg"].to_numpy()[pm["size_class"].to_numpy() == sc]
            v = v[np.isfinite(v) & (v > 0)]
            ax.hist(v, bins=edges, histtype="step", label=f"size class {sc}")
        ax.set_xscale("log")
        ax.legend(fontsize=8)
    ax.set_xlabel("average collision energy of a rock (J/kg)")
    ax.set_ylabel("number of rocks")
    ax.set_title("per-particle average collision energy")
    return save(fig, path)


def format_summary(s: dict) -> str:
    lines = [f"{s['file']}: mode {s['mode']}, sample every {s['sample_every_steps']} steps, "
             f"complete = {s['complete']}, truncated frames {s['truncated_frames']}, "
             f"contacts open at the end {s['open_at_end']}",
             f"record window {s['record_window_s'][0]:.4g} - {s['record_window_s'][1]:.4g} s: "
             f"{s['n_events_recorded']} of {s['n_events_total']} events, {s['n_rocks']} rocks, "
             f"{s['events_per_rock_per_s']:.4g} events per rock per second",
             f"{'partner':8s} {'events':>10s} {'/rock/s':>10s} {'total J':>10s} "
             f"{'p10':>10s} {'p50':>10s} {'p90':>10s} {'p99':>10s}  (J/kg)"]
    for k, d in s["by_partner"].items():
        pc = [f"{d.get(f'p{p}_J_per_kg', float('nan')):10.3g}" for p in (10, 50, 90, 99)]
        lines.append(f"{k:8s} {d['n_events']:10d} {d['events_per_rock_per_s']:10.4g} {d['total_J']:10.4g} "
                     + " ".join(pc))
    return "\n".join(lines)


def energy_balance_of(run_dir: Path, data) -> dict | None:
    """The run's energy balance: from the books of energy.h5 and post/torque.txt (LIGGGHTS), else the
    `energy_balance` entry of the folder's summary.json (the numpy DEM's exact books); None if neither."""
    folder = run_dir if run_dir.is_dir() else run_dir.parent
    a = data.attrs
    if a.get("engine") == "liggghts" and a.get("config_toml"):
        from ..config import from_dict
        from ..derived import derive
        omega = derive(from_dict(tomllib.loads(a["config_toml"]))).omega
        bal = run_energy_balance(folder, omega, float(a["dt_s"]), float(a["t_record_start_s"]))
        if bal is not None:
            return bal
    sj = folder / "summary.json"
    if sj.exists():
        try:
            return json.loads(sj.read_text()).get("energy_balance")
        except ValueError:
            return None
    return None


def format_balance(b: dict) -> str:
    """The energy balance as lines: each term (J) with its share of the drum work, the closure."""
    lines = [f"energy balance {b['window_s'][0]:.4g} - {b['window_s'][1]:.4g} s: drum work {b['drum_work_J']:.5g} J, "
             f"closure (Σ terms / drum work) {b['closure']:.4f} (tolerance {b['tolerance']:.0%})"]
    for k, v in b["terms_J"].items():
        lines.append(f"  {k:20s} {v:12.5g} J  {b['shares_of_drum_work'][k]:8.2%}")
    for kind, terms in (b.get("by_kind_J") or {}).items():
        lines.append(f"  {kind:10s} " + "  ".join(f"{t} {v:.4g}" for t, v in terms.items()) + " (J)")
    if "drum_work_from_contacts_J" in b:
        lines.append(f"  check: the walls' work from the wall contact rows {b['drum_work_from_contacts_J']:.5g} J, "
                     f"closure against it {b['closure_from_contacts']:.4f}; as torque x ω of those rows "
                     f"{b.get('drum_work_from_contacts_torque_J', float('nan')):.5g} J")
    if b.get("warning"):
        lines.append(f"warning: {b['warning']}")
    return "\n".join(lines)


def cmd_energy(args) -> int:
    from ..runfolder import check_not_killed, safe_subdir
    run_dir = Path(args.run_dir)
    if not run_dir.exists():
        raise UserError(f"run folder {run_dir} does not exist (no energy.h5 to summarise)")
    check_not_killed(run_dir)
    try:
        data = load_energy(run_dir, columns=SUMMARY_EVENT_COLUMNS)
    except EnergyDataError as e:
        raise UserError(str(e)) from None
    classes = sorted(set(data.rocks()["size_class"].tolist()))
    if args.size_class not in classes:
        raise UserError(f"--size-class = {args.size_class}: no rocks of that class in {data.path}; allowed "
                        f"{', '.join(map(str, classes)) or 'none (no rocks)'}")
    s = summary(data)
    print(format_summary(s))
    balance = energy_balance_of(run_dir, data)
    if balance is not None and "closure" in balance:
        s["energy_balance"] = balance
        print(format_balance(balance))
    if not args.no_figures:
        fig_dir = safe_subdir(run_dir if run_dir.is_dir() else run_dir.parent, "figures")
        made = []
        if s["n_events_recorded"]:
            made.append(plot_spectrum(data, fig_dir / "energy_spectrum.png", args.size_class))
            made.append(plot_mean_energy(data, fig_dir / "particle_mean_energy.png"))
        atomic_write_json(fig_dir / "energy_summary.json", s)
        for p in made:
            print(f"wrote {p}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("energy", help="collision-energy summary and figures of a run (energy.h5)",
                              description="Summary of RUN_DIR/energy.h5 (events, rate per rock, energy "
                                          "percentiles per partner kind) and figures in RUN_DIR/figures/.")
    p.add_argument("run_dir", help="run folder (or an energy.h5 file)")
    p.add_argument("--size-class", type=int, default=0, help="size class of the spectrum (0 = top size)")
    p.add_argument("--no-figures", action="store_true", help="print the summary only")
    p.set_defaults(func=cmd_energy)
