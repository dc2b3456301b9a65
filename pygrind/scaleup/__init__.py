"""pygrind.scaleup: operating-condition sweeps and the scale-up of S (Lee 2022, §3.4.5-3.4.6).

* :mod:`.austin`    Austin's empirical relations, Eqs. (3.26)-(3.28), as functions
* :mod:`.sweep`     sweep files, the resumable parallel sweep runner, SLURM job arrays
* :mod:`.analysis`  S per point and material from energy.h5, relative S vs Austin, figures
* CLI: `pygrind sweep` and `pygrind scaleup` (:mod:`pygrind.cli.sweep`)
"""
