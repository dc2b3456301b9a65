"""Regenerate the default drum meshes (thesis base case, §3.1 / Fig. 3.1) in this folder.

    python meshes/make_meshes.py [CONFIG.toml]

drum.stl     watertight drum: shell, 8 trapezoid lifters (12 mm), both end caps (normals into the free space)
shell.stl    what LIGGGHTS uses as the (still, surface-velocity) shell with end caps
lifters.stl  what LIGGGHTS rotates: the lifters' exposed faces
Every `pygrind run` writes its own copies into the run folder from its condition. This folder is
package data (pygrind/data/meshes; the repository's meshes/ links to it): importing the module
writes nothing.
"""
import sys
from pathlib import Path

from pygrind.config import load_config
from pygrind.engine.mesh import drum_mesh, lifter_mesh, mesh_quality, shell_mesh, write_stl


def main(argv: list[str]) -> None:
    here = Path(__file__).resolve().parent
    cfg = load_config(argv[0] if argv else None)
    for name, mesh in (("drum", drum_mesh(cfg)), ("shell", shell_mesh(cfg)), ("lifters", lifter_mesh(cfg))):
        if mesh is None:
            continue
        write_stl(mesh, here / f"{name}.stl")
        print(name, mesh_quality(mesh))


if __name__ == "__main__":
    main(sys.argv[1:])
