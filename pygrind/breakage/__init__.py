"""Breakage on collision-energy histories (Lee 2022, §3.3-3.4.4): probability (Eq. 3.5),
Tavares-King weakening (Eqs. 3.9-3.12), progeny sizes (Eq. 3.13, t_n family) and the specific rate
of breakage S (Eqs. 3.14-3.23) from energy.h5, reported by :func:`.report.analyse_rate` as a
:class:`.report.RateResult`.  CLI: :mod:`pygrind.cli.rate`.
"""
from .histories import Histories, histories_from_energy, load_histories  # noqa: F401
from .params import BreakageParameterError, Material  # noqa: F401
