"""pygrind.refdem - a reduced pure-numpy DEM of the ball mill, kept for cross-checking the LIGGGHTS pipeline.

Same geometry (analytic drum: :mod:`.walls`), same contact law as the deck (:mod:`.contact`, read from
LIGGGHTS-PUBLIC's hooke/stiffness + tangential history + rolling cdt), same time step and integrator
(velocity-Verlet as ``fix nve/sphere``, :mod:`.engine`), exact per-contact dissipated energy every step
allocated as in §3.3 (:mod:`.energy`), and the common run-folder outputs (:mod:`.run`): energy.h5,
series.csv, post/particles.dump, summary.json.  :mod:`.metrics` computes the cross-check quantities from
those outputs for either engine.  CLI: ``pygrind refdem`` (:mod:`pygrind.cli.refdem`).
"""
