"""Which way is up: the turns that bring each axis of an input to the pipeline's +Y, and the views
of a mesh turned up each way that the up scorer (up_scorer.py) compares.

OBJ, STL and PLY carry no up axis, and many tools write Z up.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.sample import sample_surface_points

UP_AXES = ("y", "z", "x", "-y", "-z", "-x")
# The proper turn that takes each axis to +Y, by the shortest way (Z up goes as Blender writes glTF).
UP_TURNS = {
    "y": np.eye(3),
    "-y": np.diag([1.0, -1.0, -1.0]),
    "z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "-z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "x": np.array([[0, -1.0, 0], [1, 0, 0], [0, 0, 1]]),
    "-x": np.array([[0, 1.0, 0], [-1, 0, 0], [0, 0, 1]]),
}
# Points the scorer reads from the input surface.
POINTS = 512
# The scorer judges each candidate from its four quarter turns about the vertical, mirrored and not,
# so its verdict does not hang on which way the model faces.
TWISTS = tuple(np.diag([m, 1.0, 1.0]) @ np.round(Rotation.from_euler("y", 90 * k, degrees=True).as_matrix())
               for k in range(4) for m in (1.0, -1.0))


def up_turn(axis: str) -> np.ndarray:
    """The rotation `(3,3)` that maps `axis` of the input frame to +Y."""
    return UP_TURNS[axis]


def surface_sample(vertices: np.ndarray, faces: np.ndarray, count: int = POINTS, seed: int = 0) -> np.ndarray:
    """`(count, 6)` points uniform by area on the input surface, with their faces' unit normals."""
    return np.hstack(sample_surface_points(vertices, faces, count, seed))


def candidate_views(cloud: np.ndarray, twists: tuple[np.ndarray, ...] = (np.eye(3),)) -> np.ndarray:
    """`(6, K, N, 6)`: the cloud turned up by each of `UP_AXES`, then by each of the `K` `twists`
    about the vertical, each fitted to the unit cube."""
    views = []
    for axis in UP_AXES:
        for twist in twists:
            turn = twist @ up_turn(axis)
            points, normals = cloud[:, :3] @ turn.T, cloud[:, 3:] @ turn.T
            views.append(np.hstack([UnitCube.fit(points).apply(points), normals]))
    return np.stack(views).reshape(len(UP_AXES), len(twists), *cloud.shape).astype(np.float32)
