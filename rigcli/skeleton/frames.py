"""The paper's frame: its tokens sort joints with z vertical, while rigcli's data is Y-up (glTF).

The surface points and curve joints the learned models read are in the paper's frame, where they
were trained; everything outside them is Y-up. These two maps are the only place the frames meet.
"""

import numpy as np
from scipy.spatial.transform import Rotation

# (x, y, z) Y-up -> (x, -z, y) Z-up: a proper rotation, so normals map the same way.
Y_UP_TO_PAPER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def to_paper_frame(points: np.ndarray) -> np.ndarray:
    """Y-up `(..., 3k)` coordinates (points, or points then normals) into the Z-up paper frame."""
    points = np.asarray(points, np.float64)
    return (points.reshape(*points.shape[:-1], -1, 3) @ Y_UP_TO_PAPER.T).reshape(points.shape)


def from_paper_frame(points: np.ndarray) -> np.ndarray:
    """The inverse of `to_paper_frame`."""
    points = np.asarray(points, np.float64)
    return (points.reshape(*points.shape[:-1], -1, 3) @ Y_UP_TO_PAPER).reshape(points.shape)


def turn_about_vertical(degrees: float) -> np.ndarray:
    """The `(3,3)` rotation by `degrees` about the paper frame's vertical (z)."""
    return Rotation.from_euler("z", degrees, degrees=True).as_matrix()


def vertical_turns(count: int) -> list[np.ndarray]:
    """`count` turns about the vertical, evenly spaced from none (for 8, those the selector was trained at)."""
    return [turn_about_vertical(360 * k / count) for k in range(count)]
