"""The geometric prior a guided skeleton model reads beside the points: the curve skeleton's bones.

From 4,096 points alone the transformer learns only slowly where the limbs are (after 4,300 CPU
steps it mostly reads the model's height); the curve skeleton of `geometric.py` finds them in a
fraction of a second. A guided model gets those bones as extra tokens and learns where artists put
joints relative to them, as the skinning model learns the residual to its bone heat prior.
"""

from __future__ import annotations

import numpy as np

from rigcli.geometry import bone_segments, nearest_on_segments
from rigcli.rig import Skeleton
from rigcli.skeleton.geometric import geometric_skeleton


def prior_bones(skeleton: Skeleton, count: int) -> np.ndarray:
    """`(count, 6)`: each bone's parent joint then child joint, longest bones first.

    A skeleton with more bones keeps its `count` longest; one with fewer repeats them, so every
    prior has the same length and needs no mask (a repeated key only reweights attention).
    """
    bones = skeleton.bones
    if len(bones) == 0:  # a single joint: one bone of length zero
        return np.tile(skeleton.joints[0], (count, 2))
    ends = np.hstack([skeleton.joints[bones[:, 0]], skeleton.joints[bones[:, 1]]])
    longest = np.argsort(-np.linalg.norm(ends[:, 3:] - ends[:, :3], axis=1), kind="stable")
    return ends[np.resize(longest[:count], count)]


def geometric_prior(vertices: np.ndarray, faces: np.ndarray, count: int) -> np.ndarray:
    """`prior_bones` of the mesh's curve skeleton, in the mesh's frame."""
    return prior_bones(geometric_skeleton(vertices, faces), count)


def onto_curve(joints: np.ndarray, curve: Skeleton) -> np.ndarray:
    """Each joint `(J,3)` moved to the nearest point on the bones of the curve skeleton `curve`.

    Artists put joints on a limb's centre line, which the curve skeleton traces to within a voxel or
    two; the CPU-trained model puts its joints near that line but off it. Settled onto it, sampled
    skeletons score CD-J2J 5.5 rather than 7.0 on the procedural split (7.8 rather than 8.3 on the
    held-out models of data/train).
    """
    return nearest_on_segments(joints, bone_segments(curve))[0]
