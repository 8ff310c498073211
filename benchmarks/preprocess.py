"""Time the remesh and the sampling on one model at 5k, 20k and 100k faces: python benchmarks/preprocess.py"""

import sys
import time
from pathlib import Path

import numpy as np
import pymeshlab
import trimesh

from rigcli.preprocess import sample_surface_points, sdf_remesh

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
MODEL = SHARED / "data" / "unrigged" / "magicarticulate_boy.obj"
FACE_COUNTS = (5_000, 20_000, 100_000)
REPEATS = 3


def with_face_count(mesh: trimesh.Trimesh, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The mesh subdivided past `count` faces, then decimated to it."""
    vertices, faces = mesh.vertices, mesh.faces
    while len(faces) < count:
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertices, faces))
    meshes.meshing_decimation_quadric_edge_collapse(targetfacenum=count)
    return meshes.current_mesh().vertex_matrix(), meshes.current_mesh().face_matrix()


def best_time(function, *args) -> tuple[float, tuple]:
    times, result = [], None
    for _ in range(REPEATS):
        start = time.perf_counter()
        result = function(*args)
        times.append(time.perf_counter() - start)
    return min(times), result


def main() -> None:
    if not MODEL.is_file():
        sys.exit(f"{MODEL} is not present")
    mesh = trimesh.load(MODEL, process=False)
    print(f"{MODEL.name}, best of {REPEATS}")
    print(f"{'faces':>8} {'remesh s':>9} {'sample s':>9} {'total s':>8} {'remesh faces':>13}")
    for count in FACE_COUNTS:
        vertices, faces = with_face_count(mesh, count)
        remesh_time, (coarse_vertices, coarse_faces) = best_time(sdf_remesh, vertices, faces)
        sample_time, _ = best_time(sample_surface_points, coarse_vertices, coarse_faces)
        print(
            f"{len(faces):>8} {remesh_time:>9.3f} {sample_time:>9.3f} {remesh_time + sample_time:>8.3f}"
            f" {len(coarse_faces):>13}"
        )


if __name__ == "__main__":
    main()
