"""A watertight body around a skeleton: the smooth union of one tapered capsule per bone."""

from __future__ import annotations

import numpy as np
from skimage.measure import marching_cubes

from rigcli.rig import Skeleton


def tapered_capsule_distance(
    points: np.ndarray, start: np.ndarray, end: np.ndarray, radius_start: float, radius_end: float
) -> np.ndarray:
    """Signed distance (approximate outside the tip caps) from `points` to a cone-capsule."""
    axis = end - start
    length_squared = max(float(axis @ axis), 1e-12)
    t = np.clip((points - start) @ axis / length_squared, 0.0, 1.0)
    closest = start + t[:, None] * axis
    return np.linalg.norm(points - closest, axis=1) - (radius_start + t * (radius_end - radius_start))


def smooth_min(a: np.ndarray, b: np.ndarray, blend: float) -> np.ndarray:
    """Polynomial smooth minimum: blends two distance fields within `blend` of each other."""
    h = np.clip(0.5 + 0.5 * (b - a) / blend, 0.0, 1.0)
    return b * (1 - h) + a * h - blend * h * (1 - h)


def capsule_body(
    skeleton: Skeleton, radii: np.ndarray, voxel: float, blend: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """Mesh `(vertices, faces)` of the smooth union of a capsule per bone.

    `radii[b] = (radius at parent end, radius at child end)` for bone `skeleton.bones[b]`;
    `voxel` is the marching-cubes grid spacing in the skeleton's units.
    """
    bones = skeleton.bones
    heads, tails = skeleton.joints[bones[:, 0]], skeleton.joints[bones[:, 1]]
    margin = radii.max() + blend + 2 * voxel
    low = np.minimum(heads, tails).min(axis=0) - margin
    high = np.maximum(heads, tails).max(axis=0) + margin
    axes = [np.arange(lo, hi + voxel, voxel) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    capsules = (tapered_capsule_distance(grid, h, t, r0, r1) for h, t, (r0, r1) in zip(heads, tails, radii))
    field = next(capsules)
    for capsule in capsules:
        field = smooth_min(field, capsule, blend)
    field = field.reshape([len(a) for a in axes])
    vertices, faces, _, _ = marching_cubes(field, level=0.0, spacing=(voxel,) * 3)
    return vertices + low, faces.astype(np.int64)
