"""Point clouds with normals for the skeleton model, sampled from the watertight coarse remesh."""

from __future__ import annotations

import numpy as np
import trimesh

from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.remesh import sdf_remesh

# The paper encodes 8,192 surface points into its shape tokens.
POINT_COUNT = 8192


def sample_surface_points(
    vertices: np.ndarray, faces: np.ndarray, count: int = POINT_COUNT, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """`count` points uniform by area on the surface and their faces' unit normals: (points, normals).

    The same seed gives the same points; normals point the way the faces wind (outward on `sdf_remesh`).
    """
    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
    points, face_index = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return points, mesh.face_normals[face_index]


def prepare_points(
    vertices: np.ndarray, faces: np.ndarray, count: int = POINT_COUNT, seed: int = 0,
    remesh: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, UnitCube]:
    """The model's input: points and normals `(count, 6)` in the unit cube, and the cube to map back.

    The cube is fitted to the remesh, which lies about a voxel outside the input, so every point is
    inside [-0.5, 0.5]^3; map skeletons with this cube, not one fitted to the input. `remesh` is the
    input's `sdf_remesh`, where it is made already.
    """
    coarse_vertices, coarse_faces = sdf_remesh(vertices, faces) if remesh is None else remesh
    cube = UnitCube.fit(coarse_vertices)
    points, normals = sample_surface_points(cube.apply(coarse_vertices), coarse_faces, count, seed)
    return np.hstack([points, normals]), cube
