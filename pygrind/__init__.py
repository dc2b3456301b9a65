"""pygrind: ball-mill grinding research toolkit (Lee 2022 thesis methods).

Folders show the architecture:
  engine/      LIGGGHTS adapter: mesh, deck writer, runner, output parsers
  energy/      contact dumps -> per-particle collision-energy histories (energy.h5)
  breakage/    breakage probability, Tavares-King weakening, t10/t_n progeny, rate of breakage S
  kinetics/    size-only batch grinding (Reid solution, BII, fitting)
  liberation/  coupled size-grade (Andrews-Mika / King) model, degree of liberation
  refdem/      reduced pure-numpy DEM with the same contact law (cross-check)
  scaleup/     sweeps and Austin's empirical scale-up relations
"""
from .config import MillConfig, load_config, ConfigError  # noqa: F401

__version__ = "0.1.0"
