"""Turn decoded bone tokens (tokens.py) into a valid skeleton, or say that it cannot be done."""

from __future__ import annotations

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial.distance import cdist

from rigcli.errors import SkeletonError
from rigcli.rig import Skeleton
from rigcli.skeleton.tokens import BINS

# Joints closer than this (in the unit cube) are one joint: 1.5 bins, just over a rounding step.
MERGE_TOLERANCE = 1.5 / BINS
# Any real bone beats any invented link: invented links cost this much on top of their length.
LINK_PENALTY = 10.0


def postprocess(
    joints: np.ndarray, bones: np.ndarray, root: int | None = None, centroid: np.ndarray | None = None
) -> Skeleton:
    """A valid skeleton from raw decoded joints `(J,3)` and bones `(B,2)` in the unit cube.

    Near-coincident joints merge; self-loops and repeated bones go; loops are broken at their
    longest bone and separate pieces are joined by their closest joints (a minimum spanning tree
    that prefers the emitted bones). The root is joint `root` (hierarchical ordering: the first
    bone's parent) or else the joint nearest `centroid`. Raises `SkeletonError` when nothing is left:
    no bones, or every joint merged into one.
    """
    if len(bones) == 0:
        raise SkeletonError("the sequence has no bones")
    joints, bones = merge_close_joints(np.asarray(joints, np.float64), np.asarray(bones, np.int64))
    if len(joints) < 2:
        raise SkeletonError("the sequence collapses to a single joint")
    if root is None:
        target = np.zeros(3) if centroid is None else np.asarray(centroid, np.float64)
        root = int(np.linalg.norm(joints - target, axis=1).argmin())
    tree = spanning_tree(joints, bones)
    return Skeleton.from_bones(joints, tree, root=root)


def merge_close_joints(joints: np.ndarray, bones: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joints within `MERGE_TOLERANCE` of each other (transitively) merged at their mean; bones remapped.

    The first joint of each group keeps its place in the order, so joint 0 stays joint 0.
    """
    close = scipy.sparse.csr_matrix(cdist(joints, joints) < MERGE_TOLERANCE)
    _, group = connected_components(close, directed=False)
    # Renumber groups by their first joint, so merged joint order follows the input order.
    _, first = np.unique(group, return_index=True)
    order = np.argsort(first)
    renumber = np.empty_like(order)
    renumber[order] = np.arange(len(order))
    group = renumber[group]
    counts = np.bincount(group)
    merged = np.stack([np.bincount(group, joints[:, axis]) for axis in range(3)], axis=1) / counts[:, None]
    return merged, group[bones]


def spanning_tree(joints: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """`(J-1,2)` edges of a tree over all joints, keeping as many emitted bones as form no loop."""
    distance = cdist(joints, joints)
    # Every pair may be linked at a penalty; emitted bones cost only their length (never zero,
    # which sparse graphs would read as no edge).
    weights = distance + LINK_PENALTY
    bones = bones[bones[:, 0] != bones[:, 1]]
    weights[bones[:, 0], bones[:, 1]] = weights[bones[:, 1], bones[:, 0]] = distance[bones[:, 0], bones[:, 1]] + 1e-9
    np.fill_diagonal(weights, 0.0)
    tree = minimum_spanning_tree(scipy.sparse.csr_matrix(np.triu(weights))).tocoo()
    return np.stack([tree.row, tree.col], axis=1).reshape(-1, 2)

