"""The frame LIGGGHTS' decks are written in, and how its output comes back in pygrind's world frame.

World frame (pygrind.geometry; every output, the reference DEM, the figures): the drum axis is y,
gravity -z, the cross-section lies in the x-z plane.

Engine frame (the decks, the restart files and the engine meshes ``meshes/shell.stl``,
``meshes/lifters.stl`` of a run folder): (x_e, y_e, z_e) = (y, z, x), a cyclic relabelling of the
axes. It is a proper rotation, so vectors and pseudovectors (angular velocities, torques, forces,
the shear history) map alike and every law of the contact model is unchanged. The drum axis is the
engine's x axis because the cylinder wall of LIGGGHTS 3.8 (`fix wall/gran ... primitive xcylinder
... shear`) gets its surface velocity right only about x and z: for `ycylinder` the radial vector
it crosses with the angular velocity has its x and z components swapped
(primitive_wall_definitions.h, chooseCalcRadialDistance), which would give the shell a normal
velocity.

What comes back is in world order, so no reader needs the engine frame:
  * the binary atoms dump and the contact dumps list the engine's components in world order
    (``world_order``, ``world_columns``);
  * the text snapshots carry atom-style variables named after the world columns
    (``snapshot_variable_lines``: v_x = the engine's z, ...), which `dumpfiles.read_custom` renames
    back to x, y, z, vx, ... (SNAPSHOT_RENAME).
"""
from __future__ import annotations

import numpy as np

#: engine component k is world component ENGINE_OF_WORLD[k]: x_e = y, y_e = z, z_e = x
ENGINE_OF_WORLD = (1, 2, 0)
#: world component k is engine component WORLD_OF_ENGINE[k]: x = z_e, y = x_e, z = y_e
WORLD_OF_ENGINE = (2, 0, 1)
_AXES = "xyz"


def to_engine(v) -> np.ndarray:
    """World-frame points or vectors (..., 3) in the engine frame."""
    return np.asarray(v, float)[..., list(ENGINE_OF_WORLD)]


def to_world(v) -> np.ndarray:
    """Engine-frame points or vectors (..., 3) in the world frame."""
    return np.asarray(v, float)[..., list(WORLD_OF_ENGINE)]


def world_order(first: int) -> list[int]:
    """1-based indices of a compute's 3-vector that starts at column `first`, in world order
    (x, y, z): e.g. world_order(4) = [6, 4, 5] for force_normal of pair/gran/local."""
    return [first + k for k in WORLD_OF_ENGINE]


def world_columns(name: str) -> list[str]:
    """LIGGGHTS per-atom column names of the engine components that give the world x, y, z of
    `name` ("" for position, "v" for velocity, "omega" for angular velocity; the name ends in the
    axis letter): world_columns("v") = ["vz", "vx", "vy"]."""
    return [f"{name}{_AXES[k]}" for k in WORLD_OF_ENGINE]


#: per-atom quantities the snapshots carry (world names; `snapshot_variable_lines` defines them)
SNAPSHOT_VECTORS = ("", "v")
#: dump header -> world column name, for the snapshot dumps of pygrind's decks
SNAPSHOT_RENAME = {f"v_{q}{a}": f"{q}{a}" for q in SNAPSHOT_VECTORS for a in _AXES}


def snapshot_variable_lines() -> list[str]:
    """`variable NAME atom EXPR` lines that make the world x, y, z, vx, vy, vz of every atom
    dumpable as v_x ... v_vz (SNAPSHOT_RENAME)."""
    lines = []
    for q in SNAPSHOT_VECTORS:
        for a, eng in zip(_AXES, world_columns(q)):
            lines.append(f"variable        {q}{a} atom {eng}")
    return lines


def snapshot_columns() -> str:
    """The per-atom columns of a snapshot dump: id type radius mass, world position and velocity."""
    return "id type radius mass " + " ".join(f"v_{q}{a}" for q in SNAPSHOT_VECTORS for a in _AXES)


def vector_text(v_world) -> str:
    """A world-frame vector as the engine-frame 'x y z' text of a deck."""
    return " ".join(f"{c:.10g}" for c in to_engine(v_world))
