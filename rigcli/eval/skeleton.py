"""RigNet's skeleton metrics: symmetric Chamfer distances between joints, joints and bones, and bones.

Each distance is the mean of the two directions' mean nearest distances, in the skeletons' own units;
`skeleton_metrics` measures them in the ground-truth mesh's unit cube and reports them x100 like the paper.
"""

from __future__ import annotations

import re

import numpy as np

from rigcli.geometry import bone_segments, chamfer, point_segment_distances, points_along
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton

# RigNet samples bones every 0.005 of the unit cube for the bone-to-bone distance.
BONE_SAMPLE_SPACING = 0.005

PELVIS = re.compile("pelvis|hip", re.IGNORECASE)
# A side in a joint's name: "left", "right", or a lone L or R ("Hip.L", "r_hip", "LHip" is not caught).
SIDED = re.compile("left|right|(^|[^a-z])[lr]([^a-z]|$)", re.IGNORECASE)


def cd_j2j(pred: Skeleton, gt: Skeleton) -> float:
    """Chamfer distance between the two joint sets."""
    return chamfer(pred.joints, gt.joints)


def cd_j2b(pred: Skeleton, gt: Skeleton) -> float:
    """Mean distance from each skeleton's joints to the other's bone segments, both ways."""
    forward = point_segment_distances(pred.joints, bone_segments(gt)).mean()
    backward = point_segment_distances(gt.joints, bone_segments(pred)).mean()
    return float(forward + backward) / 2


def cd_b2b(pred: Skeleton, gt: Skeleton) -> float:
    """Chamfer distance between points sampled along the bones every `BONE_SAMPLE_SPACING` (or closer)."""
    return chamfer(sample_bones(pred, BONE_SAMPLE_SPACING), sample_bones(gt, BONE_SAMPLE_SPACING))


def skeleton_metrics(pred: Skeleton, gt: Skeleton, cube: UnitCube) -> dict[str, float]:
    """CD-J2J, CD-J2B and CD-B2B x100, measured after mapping both skeletons by `cube`."""
    pred, gt = cube.apply_skeleton(pred), cube.apply_skeleton(gt)
    return {
        "cd_j2j": 100 * cd_j2j(pred, gt),
        "cd_j2b": 100 * cd_j2b(pred, gt),
        "cd_b2b": 100 * cd_b2b(pred, gt),
    }


def sample_bones(skeleton: Skeleton, spacing: float) -> np.ndarray:
    """Points along every bone, both ends included, at most `spacing` apart."""
    return np.concatenate([points_along(start, end, spacing) for start, end in bone_segments(skeleton)])


def animator_root(skeleton: Skeleton, weights: np.ndarray | None, vertices: np.ndarray) -> int:
    """The joint an animator moves the body by: the artist's root, unless it is a weightless control
    at ground level (below the lowest tenth of the mesh), and then the artist's pelvis or hips (the
    first joint so named, of no side), or where none is named, the root's child that carries the
    most joints (the body, not a leg or a tail beside it)."""
    root = skeleton.root
    low, high = vertices[:, 1].min(), vertices[:, 1].max()
    if weights is None or len(skeleton) < 2 or skeleton.joints[root, 1] > low + 0.1 * (high - low):
        return root
    if np.asarray(weights[:, root].sum()) > 0:
        return root
    named = pelvis(skeleton)
    if named is not None:
        return named
    carried = np.ones(len(skeleton), np.int64)
    for joint in skeleton.topological_order()[::-1][:-1]:  # leaves first, the root last (left out)
        carried[skeleton.parents[joint]] += carried[joint]
    children = skeleton.children(root)
    return int(children[carried[children].argmax()])


def pelvis(skeleton: Skeleton) -> int | None:
    """The first joint, root first, whose name says pelvis or hips and no side ("Hips", not "BackHip.L"); else None."""
    for joint in skeleton.topological_order():
        name = skeleton.names[joint]
        if PELVIS.search(name) and not SIDED.search(name):
            return int(joint)
    return None


def root_distance(pred: Skeleton, gt: Skeleton, gt_root: int, vertices: np.ndarray) -> float:
    """The distance from the predicted root to the ground truth's `gt_root`, as a share of the mesh's
    bounding-box diagonal."""
    diagonal = np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))
    return float(np.linalg.norm(pred.joints[pred.root] - gt.joints[gt_root]) / diagonal)
