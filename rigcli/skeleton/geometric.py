"""A template-free skeleton from the shape alone: the curve skeleton of the model's solid.

The cheap baseline that learned skeletons are measured against, and a fallback when there is no
model: voxelize the solid, thin it to curves one voxel wide, read the curves as a tree, cut the short
spurs that bumps on the surface leave, and keep a few joints along each branch.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage
import scipy.sparse
import skimage.morphology
from scipy.sparse.csgraph import minimum_spanning_tree

from rigcli.geometry import bridges, point_segment_distances, voxel_graph, voxel_index
from rigcli.preprocess.remesh import solid_voxels
from rigcli.rig import Skeleton, default_names

# Voxels along the model's largest extent; the three lengths below are fractions of that extent.
RESOLUTION = 64
# Branches from a tip to a junction shorter than this are bumps on the surface, not limbs.
SPUR_LENGTH = 0.05
# A branch bends at a joint where it strays farther than this from the straight bone...
DEVIATION = 0.02
# ... and straight stretches longer than this get evenly spaced joints, as limbs have.
BONE_LENGTH = 0.1


def geometric_skeleton(vertices: np.ndarray, faces: np.ndarray, resolution: int = RESOLUTION,
                       solid: tuple[np.ndarray, np.ndarray, float] | None = None) -> Skeleton:
    """The curve skeleton of the mesh's solid as a `Skeleton` in the mesh's frame, rooted near its centre.

    When thinning leaves less than a bone (a ball, a speck), one bone along the solid's principal axis.
    `solid` is the mesh's `solid_voxels` at `resolution`, where they are made already.
    """
    occupancy, origin, pitch = solid_voxels(vertices, faces, resolution) if solid is None else solid
    centres = origin + pitch * np.argwhere(occupancy)  # of the solid's voxels
    curve = curve_skeleton(occupancy)
    voxels = np.argwhere(curve)
    if len(voxels) < 2:
        return principal_axis_bone(centres)
    points = origin + pitch * voxels
    size = pitch * resolution
    neighbours = adjacency(spanning_tree(curve, voxels))
    prune_spurs(neighbours, points, SPUR_LENGTH * size)
    nodes, bones = simplified_bones(neighbours, points, DEVIATION * size, BONE_LENGTH * size)
    joints = points[nodes]
    degree = np.bincount(bones.ravel(), minlength=len(joints))
    # The root is the junction nearest the body's centre, as a hips or pelvis joint is.
    candidates = np.flatnonzero(degree >= 3) if (degree >= 3).any() else np.arange(len(joints))
    root = candidates[np.linalg.norm(joints[candidates] - centres.mean(axis=0), axis=1).argmin()]
    return Skeleton.from_bones(joints, bones, root=int(root))


def curve_skeleton(occupancy: np.ndarray) -> np.ndarray:
    """The solid thinned to curves one voxel wide (Lee's 3D thinning), every piece of it kept.

    scikit-image's thinning erases whole pieces whose cross-section is an even number of voxels wide
    (scikit-image#3757); those are thinned again one voxel thicker on every axis, which flips the parity.
    """
    thinned = skimage.morphology.skeletonize(occupancy)
    pieces, count = scipy.ndimage.label(occupancy, np.ones((3, 3, 3)))
    erased = np.setdiff1d(np.arange(1, count + 1), pieces[thinned])
    if len(erased):
        thicker = scipy.ndimage.binary_dilation(np.isin(pieces, erased), np.ones((2, 2, 2)))
        thinned |= skimage.morphology.skeletonize(thicker)
    return thinned


def principal_axis_bone(points: np.ndarray) -> Skeleton:
    """One bone along the points' principal axis, rooted at its first end."""
    centre = points.mean(axis=0)
    axis = np.linalg.svd(points - centre, full_matrices=False)[2][0]
    # The ends are at the 10th and 90th percentiles, well inside the solid rather than on its border.
    ends = np.quantile((points - centre) @ axis, [0.1, 0.9])
    return Skeleton(centre + np.outer(ends, axis), np.array([-1, 0]), default_names(2))


def spanning_tree(occupancy: np.ndarray, voxels: np.ndarray) -> scipy.sparse.coo_matrix:
    """The shortest tree `(N,N)` over the links between 26-neighbouring `voxels` (the True ones of
    `occupancy`), separate pieces bridged, in lengths of voxels."""
    index = voxel_index(voxels, occupancy.shape)
    return minimum_spanning_tree(voxel_graph(voxels, index) + bridges(occupancy, voxels, index)).tocoo()


def adjacency(tree: scipy.sparse.coo_matrix) -> list[set[int]]:
    """Each node's neighbours in the tree."""
    neighbours: list[set[int]] = [set() for _ in range(tree.shape[0])]
    for start, end in zip(tree.row.tolist(), tree.col.tolist()):
        neighbours[start].add(end)
        neighbours[end].add(start)
    return neighbours


def branches(neighbours: list[set[int]]) -> list[list[int]]:
    """The tree's paths between its tips and junctions, each once, as lists of nodes."""
    ends = [node for node, linked in enumerate(neighbours) if linked and len(linked) != 2]
    paths = []
    for end in ends:
        for step in neighbours[end]:
            path = [end, step]
            while len(neighbours[path[-1]]) == 2:
                path.append(next(n for n in neighbours[path[-1]] if n != path[-2]))
            # Found from both ends; a tree has one path between two nodes.
            if path[0] < path[-1]:
                paths.append(path)
    return paths


def path_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def prune_spurs(neighbours: list[set[int]], points: np.ndarray, min_length: float) -> None:
    """Cut tip-to-junction branches shorter than `min_length`, shortest first, until none is left.

    One at a time, because cutting a spur can turn its junction into the middle of a longer branch.
    """
    while True:
        spurs = []
        for path in branches(neighbours):
            degrees = len(neighbours[path[0]]), len(neighbours[path[-1]])
            if min(degrees) == 1 and max(degrees) >= 3:
                spurs.append(path if degrees[0] == 1 else path[::-1])
        lengths = [path_length(points[spur]) for spur in spurs]
        if not spurs or min(lengths) >= min_length:
            return
        spur = spurs[int(np.argmin(lengths))]
        for node in spur[:-1]:
            for linked in neighbours[node]:
                neighbours[linked].discard(node)
            neighbours[node].clear()


def simplified_bones(
    neighbours: list[set[int]], points: np.ndarray, deviation: float, bone_length: float
) -> tuple[np.ndarray, np.ndarray]:
    """The nodes kept as joints `(J,)` and bones `(B,2)` between them (indices into the nodes)."""
    chains = [np.asarray(path)[joint_positions(points[path], deviation, bone_length)] for path in branches(neighbours)]
    nodes, joint_of_node = np.unique(np.concatenate(chains), return_inverse=True)
    bones, start = [], 0
    for chain in chains:
        joints = joint_of_node[start : start + len(chain)]
        bones.append(np.stack([joints[:-1], joints[1:]], axis=1))
        start += len(chain)
    return nodes, np.concatenate(bones)


def joint_positions(path: np.ndarray, deviation: float, bone_length: float) -> list[int]:
    """Indices along a path `(P,3)`, both ends included, where its joints go.

    Split where the path strays most from the bone while it strays more than `deviation`
    (Douglas-Peucker), then split bones longer than `bone_length` evenly along the path.
    """
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    kept, pending = {0, len(path) - 1}, [(0, len(path) - 1)]
    while pending:
        first, last = pending.pop()
        if last - first < 2:
            continue
        strays = point_segment_distances(path[first + 1 : last], path[None, [first, last]])
        if strays.max() > deviation:
            split = first + 1 + int(strays.argmax())
            kept.add(split)
            pending += [(first, split), (split, last)]
            continue
        pieces = int(np.ceil((travelled[last] - travelled[first]) / bone_length))
        targets = np.linspace(travelled[first], travelled[last], pieces + 1)[1:-1]
        kept.update(np.searchsorted(travelled, targets).tolist())
    return sorted(kept)
