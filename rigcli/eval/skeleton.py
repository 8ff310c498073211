"""RigNet's skeleton metrics: symmetric Chamfer distances between joints, joints and bones, and bones.

Each distance is the mean of the two directions' mean nearest distances, in the skeletons' own units;
`skeleton_metrics` measures them in the ground-truth mesh's unit cube and reports them x100 like the paper.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton

# RigNet samples bones every 0.005 of the unit cube for the bone-to-bone distance.
BONE_SAMPLE_SPACING = 0.005


def cd_j2j(pred: Skeleton, gt: Skeleton) -> float:
    """Chamfer distance between the two joint sets."""
    return chamfer(pred.joints, gt.joints)


def cd_j2b(pred: Skeleton, gt: Skeleton) -> float:
    """Mean distance from each skeleton's joints to the other's bone segments, both ways."""
    forward = point_segment_distances(pred.joints, bone_segments(gt)).mean()
    backward = point_segment_distances(gt.joints, bone_segments(pred)).mean()
    return float(forward + backward) / 2


def cd_b2b(pred: Skeleton, gt: Skeleton, spacing: float = BONE_SAMPLE_SPACING) -> float:
    """Chamfer distance between points sampled along the bones every `spacing` (or closer)."""
    return chamfer(sample_bones(pred, spacing), sample_bones(gt, spacing))


def skeleton_metrics(pred: Skeleton, gt: Skeleton, cube: UnitCube) -> dict[str, float]:
    """CD-J2J, CD-J2B and CD-B2B x100, measured after mapping both skeletons by `cube`."""
    pred, gt = cube.apply_skeleton(pred), cube.apply_skeleton(gt)
    return {
        "cd_j2j": 100 * cd_j2j(pred, gt),
        "cd_j2b": 100 * cd_j2b(pred, gt),
        "cd_b2b": 100 * cd_b2b(pred, gt),
    }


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
    return nearest_on_segments(points, segments)[1]


def nearest_on_segments(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each point `(P,3)`, the nearest point `(P,3)` on any of the segments `(S,2,3)` and its distance `(P,)`."""
    start, direction = segments[:, 0], segments[:, 1] - segments[:, 0]
    length_squared = (direction**2).sum(axis=1)
    offset = points[:, None, :] - start[None]
    along = (offset * direction[None]).sum(axis=2) / np.maximum(length_squared, 1e-300)
    nearest = start[None] + along.clip(0.0, 1.0)[..., None] * direction[None]  # (P,S,3)
    distances = np.linalg.norm(points[:, None, :] - nearest, axis=2)
    closest = distances.argmin(axis=1)
    rows = np.arange(len(points))
    return nearest[rows, closest], distances[rows, closest]


def sample_bones(skeleton: Skeleton, spacing: float) -> np.ndarray:
    """Points along every bone, both ends included, at most `spacing` apart."""
    samples = []
    for start, end in bone_segments(skeleton):
        steps = max(1, int(np.ceil(np.linalg.norm(end - start) / spacing)))
        samples.append(start + np.linspace(0.0, 1.0, steps + 1)[:, None] * (end - start))
    return np.concatenate(samples)
