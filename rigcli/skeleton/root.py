"""Where an animator wants the root: the pelvis of a biped, the hips of a quadruped, the body of a fish.

The curve skeleton's junction nearest the solid's centre is often the chest or a limb, and on many
bodies no curve joint, nor bone, passes near the pelvis at all, so no rule that picks a curve joint
will do. A small learned head over the joint selector's last hidden states (select.py) says where
the root is: a softmax over the curve joints whose weighted mean, plus a short offset read from
the joints it weighs, is the root, so that it reaches roots off the curve too. The selected
skeleton is then rooted there: at its joint there, or at a new joint where none is close.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from rigcli.geometry import nearest_segments
from rigcli.models import ModelConfig, read_arrays
from rigcli.numpy_layers import Weights, gelu, linear, softmax
from rigcli.rig import Skeleton, default_names


@dataclass
class PointingConfig(ModelConfig):
    """A head over the selector's states that places points (`pointed`): its sizes (`width`: the
    selector's, which it reads); each point's offset is at most `offset` along each axis (in the
    unit cube); `selector` is the digest of the selector it reads (`Selector.digest`)."""

    hidden: int = 64
    offset: float = 0.25
    selector: str = ""


@dataclass
class RootConfig(PointingConfig):
    """The root finder's: a joint within `snap` of the root is the root, no new joint beside it."""

    snap: float = 0.03


class RootFinder:
    """The trained root finder as `rig` runs it: `RootHead`'s forward pass (train_root.py) in numpy."""

    def __init__(self, config: RootConfig, weights: Weights) -> None:
        self.config, self.weights = config, weights

    def position(self, hidden: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """`(3,)` the root of one curve skeleton, from its joints' selector states `hidden`
        `(J,width)` and its joints `(J,3)`, in their frame."""
        return pointed(self.weights, hidden, joints, self.config.offset)[0]


def pointed(weights: Weights, hidden: np.ndarray, joints: np.ndarray, reach: float) -> np.ndarray:
    """`(L,3)` the points a head of `weights` places over one curve skeleton (the root finder's one,
    the landmark finder's `LANDMARKS`): for each, a softmax over the joints `(J,3)` scored from their
    selector states `hidden` `(J,width)`, whose weighted mean, plus an offset of at most `reach` per
    axis read from the weighted mean state alone, is the point."""
    scores = linear(weights, "score.2", gelu(linear(weights, "score.0", hidden))).T.astype(np.float64)
    shares = softmax(scores)  # (L,J): over the joints
    pooled = (shares @ hidden).astype(np.float32)
    last = weights["offset.2.weight"].reshape(len(shares), 3, -1)  # each point's own 3 rows
    own = np.einsum("lh,lch->lc", gelu(linear(weights, "offset.0", pooled)), last)
    own = (own + weights["offset.2.bias"].reshape(len(shares), 3)).astype(np.float64)
    return shares @ joints + reach * np.tanh(own)


def rooted(skeleton: Skeleton, position: np.ndarray, snap: float) -> Skeleton:
    """`skeleton` rooted at `position` `(3,)`: at its nearest joint when that is within `snap`, else
    at a new joint there, joined where the skeleton is nearest it: into its nearest bone, which it
    splits, or hung from that bone's end. Bones turn to point away from the new root."""
    position = np.asarray(position, np.float64)
    joints, bones = skeleton.joints, skeleton.bones
    distances = np.linalg.norm(joints - position, axis=1)
    if distances.min() <= snap or len(bones) == 0:
        return Skeleton.from_bones(joints, bones, int(distances.argmin()), skeleton.names)
    closest, fraction, _ = nearest_segments(position[None], joints[bones])
    nearest, along = int(closest[0]), float(fraction[0])
    new = len(joints)
    if along <= 0 or along >= 1:
        joined = [[bones[nearest, int(along >= 1)], new]]
    else:
        joined = [[bones[nearest, 0], new], [new, bones[nearest, 1]]]
        bones = np.delete(bones, nearest, axis=0)
    return Skeleton.from_bones(np.vstack([joints, position]), np.vstack([bones, joined]), new, default_names(new + 1))


def load_root_finder(path: str | os.PathLike) -> RootFinder:
    """The root finder of a checkpoint, as numpy (config inside; optimizer state ignored)."""
    weights, config = read_arrays(path, "root")
    return RootFinder(RootConfig(**config), weights)
