"""Writes the example's collision meshes (``meshes/*.stl``): stand-ins shaped like the UR5e's links, not UR's meshes.

Each is a closed cylinder of 32 sides made by trimesh (the ``mesh`` extra), in the mesh frame the URDF places it by;
rerun to make them again (the files are committed, so the example needs nothing but a clone):

    python examples/ur5e/make_meshes.py
"""

from pathlib import Path

import trimesh

HERE = Path(__file__).resolve().parent
#: name: (radius, height, centre height), metres
MESHES = {"base": (0.075, 0.086, 0.043), "shoulder": (0.06, 0.15, 0.0), "wrist3": (0.045, 0.04, -0.02)}

if __name__ == "__main__":
    for name, (radius, height, centre) in MESHES.items():
        mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=32)
        mesh.apply_translation((0.0, 0.0, centre))
        mesh.export(HERE / "meshes" / f"{name}.stl")
        print(f"meshes/{name}.stl: {len(mesh.vertices)} vertices")
