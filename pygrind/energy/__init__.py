"""Collision energies: LIGGGHTS contact dumps -> per-particle collision-energy histories (energy.h5).

  dumps        deck lines of the contact dumps and what every column means
  extract/     the extractor, in stages: reading, kinematics, contact rebuild, episodes, allocation, storage
  reconstruct  the motion between dump samples from the contact law (pygrind.contact_law)
  store        energy.h5: writer, schema version, loaders
  analysis     spectra and per-particle summaries; impact / compare: binary-impact and mode checks

Exported (imported on first use): load_energy, EnergyData, read_energy_header, extract_run.
"""
from __future__ import annotations

from .._lazy import lazy_exports

_LAZY = {"load_energy": "pygrind.energy.store", "EnergyData": "pygrind.energy.store",
         "read_energy_header": "pygrind.energy.store", "extract_run": "pygrind.energy.extract"}
__all__ = list(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
