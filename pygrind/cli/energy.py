"""CLI: `pygrind energy RUN_DIR` prints the collision-energy summary of a run and writes its figures
into RUN_DIR/figures/ (energy_spectrum.png as Fig. 3.7, particle_mean_energy.png as Fig. 3.17;
pygrind.energy.report)."""
from __future__ import annotations

from pathlib import Path

from .. import api
from ..runfolder import safe_subdir
from . import as_flags


def cmd_energy(args) -> int:
    with as_flags(size_class="--size-class"):
        report = api.energy(args.run_dir, args.size_class)
    print(report.text())
    if not args.no_figures:
        run_dir = Path(args.run_dir)
        fig_dir = safe_subdir(run_dir if run_dir.is_dir() else run_dir.parent, "figures")
        report.save(fig_dir)
        for p in report.plot(fig_dir):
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
