"""pygrind.kinetics: size-only batch grinding kinetics (Lee 2022, §2.1.1; units mm and min).

* :mod:`.model` - S_i (Eq. 2.3/4.1), B_ij and b_ij (Eq. 2.8), batch equation (2.9) by the Reid
  solution (2.10-2.11) with a matrix-exponential fallback, BII (2.4-2.7), P80; the rate law's
  reference size and the representative size of a class as named conventions (docs/chapter4.md).
* :mod:`.fit` - least-squares estimation of A, alpha (mu, Lambda), Phi, gamma, beta with errors.
* :mod:`.spec` - TOML specs of the ``kinetics`` and ``liberate`` commands.
* :mod:`.batch` - a kinetics spec solved (and fitted) as a result object
  (:func:`~.batch.solve_kinetics` -> :class:`~.batch.KineticsResult`).
* :mod:`.commands` - the CLI sub-commands; :mod:`.plots` - figures (of result objects).
"""
