"""RigNet's skinning metrics, plus the supplement's deformation error.

All of them compare weights `(V,J)` on one skeleton: column j of both is the same joint. Weights from
different skeletons have no such correspondence, so comparing them is refused rather than guessed.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from rigcli.errors import InputError
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skinning.lbs import linear_blend_skinning, pose_transforms, random_pose

Weights = np.ndarray | scipy.sparse.spmatrix

# RigNet counts a joint as influencing a vertex above this weight.
INFLUENCE_THRESHOLD = 1e-4
# Random poses the deformation error averages over, from a fixed seed so that scores compare.
DEFORMATION_POSES = 10


def influence_precision_recall(pred: Weights, gt: Weights) -> tuple[float, float]:
    """Mean over vertices of the precision and recall of the predicted influence set."""
    pred, gt = dense_pair(pred, gt)
    predicted, actual = pred > INFLUENCE_THRESHOLD, gt > INFLUENCE_THRESHOLD
    hits = (predicted & actual).sum(axis=1)
    # A vertex with an empty set scores 0 instead of dividing by zero.
    precision = hits / np.maximum(predicted.sum(axis=1), 1)
    recall = hits / np.maximum(actual.sum(axis=1), 1)
    return float(precision.mean()), float(recall.mean())


def average_l1(pred: Weights, gt: Weights) -> float:
    """Mean over vertices of the L1 distance between weight rows (0 to 2 for normalized rows)."""
    pred, gt = dense_pair(pred, gt)
    return float(np.abs(pred - gt).sum(axis=1).mean())


def deformation_error(pred: Weights, gt: Weights, skeleton: Skeleton, vertices: np.ndarray) -> float:
    """Mean distance between vertices posed with `pred` and with `gt` weights, over random poses."""
    pred, gt = dense_pair(pred, gt)
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(DEFORMATION_POSES):
        transforms = pose_transforms(skeleton, random_pose(skeleton, rng))
        posed_pred = linear_blend_skinning(vertices, pred, transforms)
        posed_gt = linear_blend_skinning(vertices, gt, transforms)
        errors.append(np.linalg.norm(posed_pred - posed_gt, axis=1).mean())
    return float(np.mean(errors))


def skinning_metrics(
    pred: Weights,
    gt: Weights,
    skeleton: Skeleton,
    vertices: np.ndarray,
    cube: UnitCube,
) -> dict[str, float]:
    """Precision and recall (percent), average L1, and deformation error in `cube`'s units,
    for weights on the ground-truth `skeleton` and mesh `vertices`."""
    pred, gt = dense_pair(pred, gt)
    precision, recall = influence_precision_recall(pred, gt)
    return {
        "precision": 100 * precision,
        "recall": 100 * recall,
        "avg_l1": average_l1(pred, gt),
        "deformation": deformation_error(pred, gt, cube.apply_skeleton(skeleton), cube.apply(vertices)),
    }


def dense_pair(pred: Weights, gt: Weights) -> tuple[np.ndarray, np.ndarray]:
    """Both weight matrices as dense arrays; raises `InputError` unless they share V and J."""
    pred, gt = (w.toarray() if scipy.sparse.issparse(w) else np.asarray(w, np.float64) for w in (pred, gt))
    if pred.shape[1] != gt.shape[1]:
        raise InputError(
            f"skinning metrics need weights on the same skeleton: the prediction has "
            f"{pred.shape[1]} joints, the ground truth {gt.shape[1]}"
        )
    if pred.shape[0] != gt.shape[0]:
        raise InputError(f"the prediction weights {pred.shape[0]} vertices, the ground truth {gt.shape[0]}")
    return pred, gt
