"""The collision-energy report of one run (``pygrind energy``, :func:`pygrind.api.energy`): the
summary of energy.h5 per partner kind (events, rate per rock, energy percentiles), the run's energy
books, and the figures: the spectrum of one size class (thesis Fig. 3.7) and the rocks' average
collision energy (Fig. 3.17).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import from_dict, parse_toml
from ..errors import UserError
from ..figures import render
from ..fileio import atomic_write_json, read_json_object
from ..quantities import mill_quantities
from ..runfolder import check_not_killed
from .analysis import energy_spectrum, log_edges, particle_mean_energy, run_energy_balance, summary
from .store import EnergyData, EnergyDataError, load_energy

#: event columns the summary and figures read (the report loads only these)
SUMMARY_EVENT_COLUMNS = ("particle_id", "partner_kind", "t_start_s", "energy_J", "energy_J_per_kg", "stabilized",
                         "open_at_end")


def spectrum_panel(data: EnergyData, size_class: int = 0):
    """energy_spectrum.png (Fig. 3.7 style): collision frequency per particle per second against the
    mass-specific energy, log-log, for one size class."""
    sp = energy_spectrum(data, size_class)
    d = data.rocks()
    dia = d["diameter_m"].to_numpy()[d["size_class"].to_numpy() == size_class][0] * 1e3

    def draw(ax):
        ok = sp.counts > 0
        ax.loglog(sp.centers_J_per_kg[ok], sp.frequency_per_particle_s[ok], "o-", ms=3)
        ax.set_xlabel("mass-specific collision energy (J/kg)")
        ax.set_ylabel("collisions per particle per second in bin (1/s)")
        ax.set_title(f"collision energy spectrum, size class {size_class} ({dia:.3g} mm)")
        ax.grid(True, which="both", alpha=0.3)
    return ("energy_spectrum.png", (5.5, 4), 1, draw)


def mean_energy_panel(data: EnergyData):
    """particle_mean_energy.png (Fig. 3.17 style): rocks per (log) class of their average energy."""
    pm = particle_mean_energy(data)

    def draw(ax):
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
    return ("particle_mean_energy.png", (5.5, 4), 1, draw)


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
        omega = mill_quantities(from_dict(parse_toml(a["config_toml"], f"{data.path}: attribute config_toml"))).omega
        bal = run_energy_balance(folder, omega, float(a["dt_s"]), float(a["t_record_start_s"]))
        if bal is not None:
            return bal
    sj = folder / "summary.json"
    if sj.exists():
        try:
            bal = read_json_object(sj, "run summary").get("energy_balance")
        except UserError:
            return None
        return bal if isinstance(bal, dict) else None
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


@dataclass
class EnergyReport:
    """The collision-energy report of a run: `summary` (the dict of energy_summary.json, with the
    energy balance when the run has books), the data it was made from, and the size class of the
    spectrum. `table` is the per-partner summary; `save` writes energy_summary.json, `plot` the two
    figures."""
    data: EnergyData
    summary: dict
    size_class: int = 0

    @property
    def table(self) -> pd.DataFrame:
        """One row per partner kind: events, events per rock per second, total energy (J), energy
        percentiles (J/kg)."""
        return pd.DataFrame(self.summary["by_partner"]).T.rename_axis("partner")

    def text(self) -> str:
        """The report as the command prints it."""
        bal = self.summary.get("energy_balance")
        return format_summary(self.summary) + (("\n" + format_balance(bal)) if bal else "")

    def save(self, folder) -> Path:
        """energy_summary.json into folder."""
        return atomic_write_json(Path(folder) / "energy_summary.json", self.summary)

    def plot(self, target=None):
        """The spectrum and the per-rock mean energy (none without recorded events)."""
        panels = [spectrum_panel(self.data, self.size_class), mean_energy_panel(self.data)] \
            if self.summary["n_events_recorded"] else []
        return render(target, panels)


def energy_report(source, size_class: int = 0) -> EnergyReport:
    """The report of a run folder (or its energy.h5): UserError if the folder does not exist, holds
    a killed or running run, has no readable energy.h5, or no rock of `size_class`."""
    run_dir = Path(source)
    if not run_dir.exists():
        raise UserError(f"run folder {run_dir} does not exist (no energy.h5 to summarise)")
    check_not_killed(run_dir)
    try:
        data = load_energy(run_dir, columns=SUMMARY_EVENT_COLUMNS)
    except EnergyDataError as e:
        raise UserError(str(e)) from None
    classes = sorted(set(data.rocks()["size_class"].tolist()))
    if size_class not in classes:
        raise UserError(f"size_class = {size_class}: no rocks of that class in {data.path}; allowed "
                        f"{', '.join(map(str, classes)) or 'none (no rocks)'}")
    s = summary(data)
    balance = energy_balance_of(run_dir, data)
    if balance is not None and "closure" in balance:
        s["energy_balance"] = balance
    return EnergyReport(data, s, size_class)
