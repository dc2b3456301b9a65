"""Grinding simulated in the DEM itself (Lee 2022, §3.3, §3.4.1, Figs. 3.5-3.9).

Rocks break per collision from their recorded collision energies (Eq. 3.5, weakening Eqs. 3.9-3.12),
broken rocks are replaced by their progeny (t10 Eq. 3.13 -> t_n -> sqrt(2) classes, §3.3.2) in cycles
of LIGGGHTS runs, and the top size's first-order plot is compared with S from the basic energy data.

* :mod:`.population` - the charge, its size classes, mass ledgers and the regeneration
* :mod:`.decide`     - the seeded per-collision breakage rule applied to a segment's collisions
* :mod:`.cycle`      - cycle manager (resume), S from the basic energy data, summary.json
* :mod:`.state`      - the typed grind state, state.json
* :mod:`.plots`      - first-order plot, size distributions, snapshots
* :mod:`.synthetic`  - a stand-in engine with known collision statistics (tests)
* :mod:`.extract`    - energy extraction of a run with an explicit population
* CLI: `pygrind grind` (:mod:`pygrind.cli.grind`)
"""
