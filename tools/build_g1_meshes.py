"""Build the G1's visual meshes that ship with rgmt (run once, when the asset changes; never at run time).

    pip install trimesh fast-simplification
    python tools/build_g1_meshes.py --src ../shared/peers/twist2/meshes --budget-mb 4.5

Unitree's STL meshes of the G1 rev 1.0 (BSD-3-Clause, as published in unitreerobotics/unitree_ros;
a copy travels with the TWIST2 release) are 19 MB at full resolution. Every drawing of the robot
needs far less: each mesh is decimated to the same share of its triangles (quadric edge collapse,
``fast_simplification``) so that the set fits ``--budget-mb`` as binary STL, with a floor per mesh
so that small parts keep their shape. The physics model never reads these files
(``rgmt/robot/visual.py`` adds them to a drawing-only copy of the model).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "rgmt" / "robot" / "assets" / "meshes"
STL_HEADER_BYTES, STL_FACE_BYTES = 84, 50  # binary STL: 80-byte header + count, 50 bytes a triangle


def _decimate(mesh, faces: int):
    import fast_simplification
    import trimesh

    if faces >= len(mesh.faces):
        return mesh
    v, f = fast_simplification.simplify(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces), 1.0 - faces / len(mesh.faces))
    return trimesh.Trimesh(v, f, process=True)


def main(argv=None) -> int:
    import trimesh

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--src", type=Path, required=True, help="folder of Unitree's G1 STL files")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--budget-mb", type=float, default=4.5, help="total size of the written STL files (MB)")
    p.add_argument("--min-faces", type=int, default=400, help="no mesh is decimated below this many triangles")
    args = p.parse_args(argv)

    from rgmt.robot.visual import MESHES

    files = sorted({m.file for m in MESHES})
    meshes = {}
    for name in files:
        path = args.src / name.replace(".stl", ".STL")
        if not path.is_file():
            path = args.src / name
        if not path.is_file():
            print(f"error: {path} is missing, --src must hold Unitree's G1 meshes", file=sys.stderr)
            return 2
        meshes[name] = trimesh.load_mesh(path, process=True)
    total = sum(len(m.faces) for m in meshes.values())
    budget_faces = (args.budget_mb * 1e6 - STL_HEADER_BYTES * len(meshes)) / STL_FACE_BYTES
    ratio = min(1.0, budget_faces / total)
    args.out.mkdir(parents=True, exist_ok=True)
    written = 0
    for name, mesh in meshes.items():
        target = max(args.min_faces, int(len(mesh.faces) * ratio))
        small = _decimate(mesh, target)
        small.export(args.out / name, file_type="stl")
        size = (args.out / name).stat().st_size
        written += size
        print(f"{name:32s} {len(mesh.faces):7d} -> {len(small.faces):6d} triangles, {size / 1e3:7.1f} kB")
    print(f"{len(meshes)} meshes, {total} -> about {int(total * ratio)} triangles (x{ratio:.3f}), {written / 1e6:.2f} MB in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
