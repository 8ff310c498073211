"""The landmark finder's second stage: each landmark moved by what the mesh's surface round it shows.

The first stage (landmarks.py) reads the curve skeleton, which says where the limbs and the trunk
run but not where along a thigh the leg's head sits, nor how deep a wrist is in its sleeve. Here
each landmark reads the surface points (with their normals) in two balls round it, a near one and
a far one, in the body's frame: up, across (the character's left, or for a limb joint its own
side's outward way, so one model serves both sides) and forward (where the toes point). A small
point network, shared by the landmarks and told which one it reads, says how far to move it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigcli.models import ModelConfig
from rigcli.numpy_layers import Weights, gelu, linear
from rigcli.preprocess.normalize import UnitCube
from rigcli.skeleton.landmarks import CENTRE, LANDMARKS, PAIRS
from rigcli.skeleton.names import SIDES

# The limb joints moved: not the clavicles nor the toes, nor the elbows, whose moves shorten the
# forearm that a hand's fingers are measured by (template.py) more than they bring the elbows nearer.
PARTS = ("Arm", "Hand", "UpLeg", "Leg", "Foot")
ROLES = CENTRE + PARTS
# (landmark, role, side): side 1 reads the body mirrored, its outward way being the character's right.
MOVED = tuple((LANDMARKS.index(role), r, 0) for r, role in enumerate(CENTRE)) + tuple(
    (LANDMARKS.index(side + part), len(CENTRE) + r, s) for r, part in enumerate(PARTS) for s, side in enumerate(SIDES))
BALLS = ("near", "far")


@dataclass
class SurfaceConfig(ModelConfig):
    """The surface stage's: the balls' radii, `near` and `far`, as shares of the body's height, each
    read as at most `count` of the first `points` of the selector's surface samples
    (`mesh_frame_points`); a landmark moves at most `near` along each axis."""

    width: int = 64
    points: int = 4096
    count: int = 128
    near: float = 0.1
    far: float = 0.25


def mesh_frame_points(cloud: np.ndarray, cube: UnitCube, count: int) -> np.ndarray:
    """`(count,6)` of the points the selector read, `cloud` `(N,6)` in their unit `cube` and in random
    order (`Prepared.points`), in the mesh's frame with their normals: the surface the stage reads."""
    cloud = cloud[:count]
    return np.hstack([cube.invert(cloud[:, :3]), cloud[:, 3:]]).astype(np.float32)


def body_axes(landmarks: np.ndarray) -> np.ndarray:
    """`(3,3)` rows: the character's left (from its pairs, `sided`), up (+Y) and forward, the
    horizontal way across the left that its toes point, from its landmarks `(L,3)`."""
    left = (landmarks[PAIRS[:, 0]] - landmarks[PAIRS[:, 1]]).sum(axis=0) * [1.0, 0.0, 1.0]
    left = left / max(float(np.linalg.norm(left)), 1e-12)
    up = np.array([0.0, 1.0, 0.0])
    forward = np.cross(left, up)
    toes, ankles = ([LANDMARKS.index(side + part) for side in SIDES] for part in ("ToeBase", "Foot"))
    if (landmarks[toes] - landmarks[ankles]).sum(axis=0) @ forward < 0:
        forward = -forward
    return np.stack([left, up, forward])


def ball(points: np.ndarray, centre: np.ndarray, axes: np.ndarray, radius: float, count: int,
         rng: np.random.Generator) -> np.ndarray:
    """`(n,6)`, n at most `count` (drawn by `rng`): the `points` `(N,6)` within `radius` of `centre`,
    their positions from it over `radius` and their normals, along `axes` `(3,3)`."""
    offsets = (points[:, :3] - centre) @ axes.T / radius
    inside = np.flatnonzero((offsets**2).sum(axis=1) < 1)
    if len(inside) > count:
        inside = rng.choice(inside, count, replace=False)
    return np.concatenate([offsets[inside], points[inside, 3:] @ axes.T], axis=1).astype(np.float32)


def moved_axes(axes: np.ndarray, side: int) -> np.ndarray:
    """`axes` as the landmark of `side` (`MOVED`) reads the body: the right side's mirrored across."""
    return axes * np.array([1.0 - 2 * side, 1.0, 1.0])[:, None]


class SurfaceRefiner:
    """The trained surface stage as `rig` runs it: `SurfaceHead`'s forward pass
    (train_landmark_surface.py) in numpy."""

    def __init__(self, config: SurfaceConfig, weights: Weights) -> None:
        self.config, self.weights = config, weights

    def refined(self, landmarks: np.ndarray, points: np.ndarray) -> np.ndarray:
        """`landmarks` `(L,3)` (sided, in the mesh's frame) with the `MOVED` ones moved as the
        surface `points` `(N,6)` (`mesh_frame_points`) round them say."""
        low, height = points[:, 1].min(), max(float(np.ptp(points[:, 1])), 1e-12)
        axes, rng = body_axes(landmarks), np.random.default_rng(0)
        moved = landmarks.copy()
        for landmark, role, side in MOVED:
            along = moved_axes(axes, side)
            balls = [ball(points, landmarks[landmark], along, getattr(self.config, size) * height, self.config.count, rng)
                     for size in BALLS]
            step = self.step(balls, role, (landmarks[landmark, 1] - low) / height)
            moved[landmark] = landmarks[landmark] + self.config.near * height * step @ along
        return moved

    def step(self, balls: list[np.ndarray], role: int, level: float) -> np.ndarray:
        """`(3,)` the move along the landmark's axes, in near radii, from its balls' points."""
        pooled = [pooled_points(self.weights, size, points, self.config.width) for size, points in zip(BALLS, balls)]
        features = np.concatenate([*pooled, self.weights["role.weight"][role], [level]]).astype(np.float32)
        return np.tanh(linear(self.weights, "out.2", gelu(linear(self.weights, "out.0", features))))


def pooled_points(weights: Weights, size: str, points: np.ndarray, width: int) -> np.ndarray:
    """`(width,)` the point network `size` of `points` `(n,6)`, max-pooled over them (zeros for none)."""
    if len(points) == 0:
        return np.zeros(width, np.float32)
    return gelu(linear(weights, f"{size}.2", gelu(linear(weights, f"{size}.0", points)))).max(axis=0)
