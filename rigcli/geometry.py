"""Geometry the skeleton, the skinning and the scores share: points against segments, Chamfer
distance, and the graph of a voxelized solid with its separate pieces bridged."""

from __future__ import annotations

import itertools

import numpy as np
import scipy.ndimage
import scipy.sparse
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import cKDTree

from rigcli.rig import Skeleton

# Half of the 26 neighbour offsets: each voxel links to these neighbours, and the others link to it.
NEIGHBOURS = np.array([offset for offset in itertools.product((-1, 0, 1), repeat=3) if offset > (0, 0, 0)])


def unit(vectors: np.ndarray) -> np.ndarray:
    """`vectors` `(..., 3)` scaled to length 1 along their last axis."""
    vectors = np.asarray(vectors, np.float64)
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance between point sets `(N,3)` and `(M,3)`."""
    forward = cKDTree(b).query(a)[0].mean()
    backward = cKDTree(a).query(b)[0].mean()
    return float(forward + backward) / 2


def bone_segments(skeleton: Skeleton) -> np.ndarray:
    """Bone segments `(B,2,3)`; a single joint, having no bones, is a segment of length zero."""
    bones = skeleton.bones if len(skeleton) > 1 else np.zeros((1, 2), np.int64)
    return skeleton.joints[bones]


def point_segment_distances(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance `(P,)` from each point to the nearest of the segments `(S,2,3)`."""
    return nearest_segments(points, segments)[2]


def nearest_segments(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each point `(P,3)`, the nearest of the segments `(S,2,3)`: its index `(P,)`, where on it
    the nearest point lies (`segment_fractions`) `(P,)`, and the distance to it `(P,)`."""
    start, direction = segments[:, 0], segments[:, 1] - segments[:, 0]
    fractions = segment_fractions(points, segments)
    nearest = start[None] + fractions[..., None] * direction[None]  # (P,S,3)
    distances = np.linalg.norm(points[:, None, :] - nearest, axis=2)
    closest = distances.argmin(axis=1)
    rows = np.arange(len(points))
    return closest, fractions[rows, closest], distances[rows, closest]


def segment_fractions(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """`(P,S)` where on each segment `(S,2,3)` the nearest point to each point `(P,3)` lies: 0 at its
    start, 1 at its end."""
    start, direction = segments[:, 0], segments[:, 1] - segments[:, 0]
    offset = points[:, None, :] - start[None]
    along = (offset * direction[None]).sum(axis=2) / np.maximum((direction**2).sum(axis=1), 1e-300)
    return along.clip(0.0, 1.0)


def points_along(start: np.ndarray, end: np.ndarray, spacing: float) -> np.ndarray:
    """Points from `start` to `end` `(3,)`, both included, at most `spacing` apart (two for a point)."""
    steps = max(1, int(np.ceil(np.linalg.norm(end - start) / spacing)))
    return start + np.linspace(0.0, 1.0, steps + 1)[:, None] * (end - start)


def voxel_index(cells: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """The grid `shape` plus a border of one on every side, holding each of the voxels `cells`
    `(N,3)` index at its place (shifted by one) and -1 elsewhere: the border spares bound checks."""
    index = np.full(np.array(shape) + 2, -1, np.int64)
    index[tuple((cells + 1).T)] = np.arange(len(cells))
    return index


def voxel_graph(cells: np.ndarray, index: np.ndarray) -> scipy.sparse.csr_matrix:
    """Links `(N,N)` from each of the voxels `cells` to its 26-neighbours among them in the
    `NEIGHBOURS` directions (each pair once: add the transpose for both ways), at their centres'
    distance in voxels; `index` is `voxel_index`'s."""
    rows, cols, lengths = [], [], []
    for offset in NEIGHBOURS:
        other = index[tuple((cells + 1 + offset).T)]
        linked = np.flatnonzero(other >= 0)
        rows.append(linked)
        cols.append(other[linked])
        lengths.append(np.full(len(linked), np.linalg.norm(offset)))
    size = (len(cells), len(cells))
    return scipy.sparse.csr_matrix((np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))), size)


def bridges(occupancy: np.ndarray, cells: np.ndarray, index: np.ndarray) -> scipy.sparse.csr_matrix:
    """Straight links `(N,N)`, both ways, that join the 26-connected pieces of the voxels `cells`
    (the True ones of `occupancy`) along a minimum spanning tree, their lengths in voxels; `index`
    is `voxel_index`'s.

    Candidate pairs come from the voxel Voronoi diagram: two neighbouring cells whose nearest
    voxels lie in different pieces; the spanning tree keeps each piece's shortest way out.
    """
    labels, pieces = scipy.ndimage.label(occupancy, structure=np.ones((3, 3, 3)))
    if pieces <= 1:
        return scipy.sparse.csr_matrix((len(cells), len(cells)))
    nearest = scipy.ndimage.distance_transform_edt(~occupancy, return_distances=False, return_indices=True)
    owner = index[tuple(nearest + 1)]
    piece = labels[tuple(cells.T)] - 1
    a = np.concatenate([np.delete(owner, -1, axis).ravel() for axis in range(3)])
    b = np.concatenate([np.delete(owner, 0, axis).ravel() for axis in range(3)])
    keep = piece[a] != piece[b]
    a, b = a[keep], b[keep]
    length = np.linalg.norm(cells[a] - cells[b], axis=1)
    # Shortest candidate per pair of pieces: sort by length, keep each pair's first.
    order = np.argsort(length, kind="stable")
    pairs = np.sort(np.stack([piece[a], piece[b]], axis=1)[order], axis=1)
    pairs, first = np.unique(pairs, axis=0, return_index=True)
    chosen = order[first]
    between = scipy.sparse.csr_matrix((length[chosen], pairs.T), shape=(pieces, pieces))
    tree = minimum_spanning_tree(between).tocoo()
    lookup = {(p, q): i for (p, q), i in zip(pairs.tolist(), chosen.tolist())}
    picked = np.array([lookup[(p, q)] for p, q in zip(tree.row.tolist(), tree.col.tolist())])
    return symmetric(a[picked], b[picked], length[picked], len(cells))


def symmetric(a: np.ndarray, b: np.ndarray, lengths: np.ndarray, count: int) -> scipy.sparse.csr_matrix:
    """The `(count,count)` graph with an edge of each length between `a` and `b`, both ways."""
    both = (np.concatenate([a, b]), np.concatenate([b, a]))
    return scipy.sparse.csr_matrix((np.concatenate([lengths, lengths]), both), shape=(count, count))
