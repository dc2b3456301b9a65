"""pygrind.liberation: coupled size-grade (liberation) model (Lee 2022, §2.1.1.4 and Ch. 4;
units mm and min).

* :mod:`.grades` - 12 grade classes, King's bounds (2.13-2.15), beta progeny grades (2.16-2.26)
  with exact mean-grade conservation.
* :mod:`.model` - Eq. (2.12) assembly and matrix-exponential solution, degree of liberation,
  time-to-target and P80 (Fig. 4.15), fitting delta0 and eta.
* :mod:`.texture` - liberation sizes from a grain-size distribution (§4.3.3, Table 4.5).
* :mod:`.batch` - a liberate spec's feed and model, its solution as a result object
  (:func:`~.batch.solve_liberation` -> :class:`~.batch.LiberationResult`).
"""
