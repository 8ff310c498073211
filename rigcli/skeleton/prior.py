"""The geometric prior a guided skeleton model reads beside the points: the curve skeleton's bones.

From 4,096 points alone the transformer learns only slowly where the limbs are (after 4,300 CPU
steps it mostly reads the model's height); the curve skeleton of `geometric.py` finds them in a
fraction of a second. A guided model gets those bones as extra tokens and learns where artists put
joints relative to them, as the skinning model learns the residual to its geodesic prior.
"""

from __future__ import annotations

import numpy as np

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
