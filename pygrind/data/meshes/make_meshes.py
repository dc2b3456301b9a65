"""Regenerate the default drum meshes (thesis base case, §3.1 / Fig. 3.1) in this folder, in the world
frame (drum axis y; pygrind.geometry).

    python meshes/make_meshes.py [CONFIG.toml]

drum.stl     watertight drum: shell, 8 trapezoid lifters (12 mm), both end caps (normals into the free space)
shell.stl    the still mesh LIGGGHTS is given: the two end caps (its shell is a primitive cylinder;
             with mill.shell_wall = 'facets' the faceted shell with its caps)
lifters.stl  what LIGGGHTS rotates: the lifters' exposed faces
Every `pygrind run` writes its own copies into the run folder from its condition (the engine meshes
in LIGGGHTS' frame, pygrind.engine.frame). This folder is package data (pygrind/data/meshes; the
repository's meshes/ links to it): importing the module writes nothing.
"""
import sys
from pathlib import Path

from pygrind.config import load_config
from pygrind.engine.mesh import drum_mesh, engine_meshes, mesh_quality, write_stl
from pygrind.geometry import DrumGeometry


def main(argv: list[str]) -> None:
    here = Path(__file__).resolve().parent
    cfg = load_config(argv[0] if argv else None)
    g = DrumGeometry.from_config(cfg)
    for name, mesh in {"drum": drum_mesh(cfg, g), **engine_meshes(cfg, g)}.items():
        write_stl(mesh, here / f"{name}.stl")
        print(name, mesh_quality(mesh))


if __name__ == "__main__":
    main(sys.argv[1:])
