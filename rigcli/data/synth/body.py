"""A watertight body grown around a skeleton: the smooth union of shapes, each owned by one joint.

Every shape (a tapered capsule along a bone, an ellipsoid for a head or a belly, a thin shell for
a skirt or cape) belongs to the joint that moves it, so ground-truth skinning weights follow from
the same distance fields that made the surface: a vertex is weighted to the joints whose shapes it
lies on, blending smoothly where shapes meet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skimage.measure import marching_cubes


# Far-outside value for grid points no shape reaches (finite, so smooth_min stays exact).
FAR = 1e3


@dataclass(frozen=True)
class Capsule:
    """A cone-capsule from `start` (radius `radius_start`) to `end` (radius `radius_end`)."""

    joint: int
    start: np.ndarray
    end: np.ndarray
    radius_start: float
    radius_end: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        axis = self.end - self.start
        t = np.clip((points - self.start) @ axis / max(float(axis @ axis), 1e-12), 0.0, 1.0)
        closest = self.start + t[:, None] * axis
        radius = self.radius_start + t * (self.radius_end - self.radius_start)
        return np.linalg.norm(points - closest, axis=1) - radius

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        reach = max(self.radius_start, self.radius_end)
        return np.minimum(self.start, self.end) - reach, np.maximum(self.start, self.end) + reach


@dataclass(frozen=True)
class Ellipsoid:
    """An ellipsoid at `center` with semi-axes `radii` along the columns of `rotation`."""

    joint: int
    center: np.ndarray
    radii: np.ndarray
    rotation: np.ndarray

    def distance(self, points: np.ndarray) -> np.ndarray:
        local = (points - self.center) @ self.rotation / self.radii
        # Scaled distance: exact on the surface, a smooth bound elsewhere (enough for smooth_min).
        return (np.linalg.norm(local, axis=1) - 1.0) * self.radii.min()

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        reach = np.abs(self.rotation) @ self.radii
        return self.center - reach, self.center + reach


@dataclass(frozen=True)
class FlatEllipsoid(Ellipsoid):
    """An ellipsoid whose distance stays near the true one however flat it is (a fin, a feather, a
    fish's flank), where `Ellipsoid`'s bound shrinks with the thinnest axis and swells a flat shape
    out to its bounding box under the smooth union."""

    def distance(self, points: np.ndarray) -> np.ndarray:
        local = (points - self.center) @ self.rotation / self.radii
        scaled = np.linalg.norm(local, axis=1)
        gradient = np.linalg.norm(local / self.radii, axis=1)
        return scaled * (scaled - 1.0) / np.maximum(gradient, 1e-12)


@dataclass(frozen=True)
class Box:
    """A box at `center` with half sizes `half_extents` along the columns of `rotation`, its edges
    rounded by `rounding`: lids, doors, blades and the links of machines."""

    joint: int
    center: np.ndarray
    half_extents: np.ndarray
    rotation: np.ndarray
    rounding: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        excess = np.abs((points - self.center) @ self.rotation) - (self.half_extents - self.rounding)
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
        return outside + np.minimum(excess.max(axis=1), 0.0) - self.rounding

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        reach = np.abs(self.rotation) @ self.half_extents
        return self.center - reach, self.center + reach


@dataclass(frozen=True)
class Disc:
    """A cylinder of `radius` and `half_thickness` along unit `normal`, its rim rounded by
    `rounding`: wheels, bases, turntables and the knuckles of hinges."""

    joint: int
    center: np.ndarray
    normal: np.ndarray
    radius: float
    half_thickness: float
    rounding: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        offset = points - self.center
        axial = offset @ self.normal
        radial = np.linalg.norm(offset - axial[:, None] * self.normal, axis=1)
        excess = np.stack([radial - self.radius, np.abs(axial) - self.half_thickness], axis=1) + self.rounding
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
        return outside + np.minimum(excess.max(axis=1), 0.0) - self.rounding

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        reach = self.radius * np.sqrt(1.0 - self.normal**2) + self.half_thickness * np.abs(self.normal)
        return self.center - reach, self.center + reach


Shape = Capsule | Ellipsoid | FlatEllipsoid | Box | Disc


def smooth_min(a: np.ndarray, b: np.ndarray, blend: float) -> np.ndarray:
    """Polynomial smooth minimum: the union of two distance fields, rounded within `blend`."""
    h = np.clip(0.5 + 0.5 * (b - a) / blend, 0.0, 1.0)
    return b * (1 - h) + a * h - blend * h * (1 - h)


def body_mesh(shapes: list[Shape], voxel: float, blend: float) -> tuple[np.ndarray, np.ndarray]:
    """Marching-cubes mesh `(vertices, faces)` of the smooth union of `shapes` on a `voxel` grid.

    Each shape is evaluated only inside its own bounding box, so the cost is the shapes' volume,
    not the number of shapes times the whole grid.
    """
    lows, highs = zip(*(shape.bounds() for shape in shapes))
    margin = blend + 2 * voxel
    low = np.min(lows, axis=0) - margin
    shape_of_grid = np.ceil((np.max(highs, axis=0) + margin - low) / voxel).astype(int) + 1
    field = np.full(shape_of_grid, FAR)
    for shape, shape_low, shape_high in zip(shapes, lows, highs):
        start = np.maximum(np.floor((shape_low - margin - low) / voxel).astype(int), 0)
        stop = np.minimum(np.ceil((shape_high + margin - low) / voxel).astype(int) + 1, shape_of_grid)
        axes = [np.arange(a, b) for a, b in zip(start, stop)]
        points = low + voxel * np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        block = tuple(slice(a, b) for a, b in zip(start, stop))
        field[block] = smooth_min(field[block], shape.distance(points).reshape(stop - start), blend)
    vertices, faces, _, _ = marching_cubes(field, level=0.0, spacing=(voxel,) * 3)
    return vertices + low, faces.astype(np.int64)


def shape_weights(
    vertices: np.ndarray, shapes: list[Shape], joint_count: int, falloff: float
) -> np.ndarray:
    """`(V,J)` weights from how close each vertex is to each joint's shapes; rows sum to 1.

    A vertex on one shape only belongs to that shape's joint; near a seam between two shapes the
    weights blend over about `falloff`. Influences under 1% are dropped, as an artist would.
    """
    nearest = np.full((len(vertices), joint_count), np.inf)
    for shape in shapes:
        nearest[:, shape.joint] = np.minimum(nearest[:, shape.joint], shape.distance(vertices))
    gap = nearest - nearest.min(axis=1, keepdims=True)
    weights = np.exp(-gap / falloff)
    weights[weights < 0.01 * weights.max(axis=1, keepdims=True)] = 0.0
    return weights / weights.sum(axis=1, keepdims=True)
