"""A clean watertight coarse mesh from any triangle soup, via a signed distance field and Marching Cubes.

The paper samples its point clouds from such a coarse mesh so that every data source looks alike. The
sign comes from a flood fill rather than from face orientation or ray parity, which artist meshes break:
grid voxels farther than `LEVEL` voxels from the surface that the grid border reaches are outside, and
everything else is solid. So open seams and cracks narrower than about two voxels close, inner shells,
duplicate faces and cavities vanish, and self-intersections do not matter. The surface returned is the
distance-`LEVEL` offset of the input seen from outside: about one voxel outside the input's surface.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage
import skimage.measure

from rigcli.errors import InputError
from rigcli.preprocess import raycasting
from rigcli.preprocess.normalize import UnitCube

# Voxels along the input's largest extent. Parts survive however thin (they become slabs two voxels
# thick), but gaps narrower than two voxels close: at 128 that is about the gap between a figure's
# fingers or between a tail and a leg. A finer grid keeps narrower gaps, in more time and triangles.
RESOLUTION = 128

# The offset, in voxels. It must exceed half a voxel so that the band of voxels nearer than it to a
# surface blocks the flood fill everywhere; one voxel leaves a margin and keeps the result close.
LEVEL = 1.0

# Distances are exact below this many voxels, enough for Marching Cubes to interpolate across `LEVEL`.
BAND = LEVEL + 1.0

# Distances are refined coarse to fine from blocks of this many voxels a side (a power of two).
BLOCK = 16


def sdf_remesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A watertight, outward-wound mesh of the input's solid, in the input's frame: (vertices, faces)."""
    distance, origin, pitch = truncated_distance(vertices, faces, RESOLUTION)
    near = distance <= LEVEL * pitch
    interior = scipy.ndimage.binary_fill_holes(near) & ~near
    field = np.where(interior, -distance, distance)
    grid_vertices, grid_faces, _, _ = skimage.measure.marching_cubes(
        field, LEVEL * pitch, spacing=(pitch,) * 3, allow_degenerate=False
    )
    return grid_vertices + origin, grid_faces.astype(np.int64)


def solid_voxels(
    vertices: np.ndarray, faces: np.ndarray, resolution: int = RESOLUTION
) -> tuple[np.ndarray, np.ndarray, float]:
    """Voxels of the input's solid: (occupancy (X,Y,Z) bool, origin (3,), pitch), in the input's frame.

    The centre of voxel (i, j, k) is `origin + pitch * (i, j, k)`, and `pitch` is the input's largest
    extent over `resolution`. Solid voxels are those the outside cannot reach: the input's interior and
    every voxel whose centre is within `LEVEL` voxels of its surface, so even parts thinner than a voxel
    are occupied and connected. The grid has a margin of empty voxels on every side.
    """
    distance, origin, pitch = truncated_distance(vertices, faces, resolution)
    return scipy.ndimage.binary_fill_holes(distance <= LEVEL * pitch), origin, pitch


def truncated_distance(
    vertices: np.ndarray, faces: np.ndarray, resolution: int = RESOLUTION
) -> tuple[np.ndarray, np.ndarray, float]:
    """Unsigned distance from each voxel centre to the surface, truncated at `BAND` voxels.

    Returns (distance (X,Y,Z), origin (3,), pitch) in the input's frame, voxel centres as in
    `solid_voxels`. The grid covers the input with a margin wider than the band, rounded up to whole
    blocks.
    """
    vertices, faces = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    if len(faces) == 0 or faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError("the mesh has no triangles to remesh")
    if resolution < 8:
        raise ValueError(f"resolution must be at least 8 voxels, got {resolution}")
    # Work in the unit cube, where float32 (all the ray-casting scene takes) is ample.
    cube = UnitCube.fit(vertices)
    unit = cube.apply(vertices)
    pitch = 1.0 / resolution
    margin = np.ceil(BAND) + 1
    # Half a voxel off the bounding box, so flat faces there never lie exactly at the offset `LEVEL`.
    low = unit.min(axis=0) - (margin + 0.5) * pitch
    shape = BLOCK * np.ceil((np.ptp(unit, axis=0) / pitch + 2 * margin + 1) / BLOCK).astype(np.int64)

    triangles = raycasting.scene(unit, faces)

    def distance_to(indices: np.ndarray) -> np.ndarray:
        return triangles.compute_distance(raycasting.points(low + pitch * indices)).numpy()

    # Refine only blocks that may hold a voxel within the band: distance is 1-Lipschitz, so a block whose
    # centre is farther than band + its half diagonal is beyond the band everywhere.
    band = BAND * pitch
    octants = np.indices((2, 2, 2)).reshape(3, -1).T
    corners = np.indices(shape // BLOCK).reshape(3, -1).T * BLOCK
    size = BLOCK
    while size > 1:
        half_diagonal = pitch * np.sqrt(3) * (size - 1) / 2
        near = distance_to(corners + (size - 1) / 2) < band + half_diagonal
        size //= 2
        corners = (corners[near, None] + size * octants).reshape(-1, 3)
    distance = np.full(shape, band, np.float32)
    distance[tuple(corners.T)] = np.minimum(distance_to(corners), band)
    return distance / np.float32(cube.scale), cube.invert(low), pitch / cube.scale
