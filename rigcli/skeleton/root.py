"""Where an animator wants the root: the pelvis of a biped, the hips of a quadruped, the body of a fish.

The curve skeleton's junction nearest the solid's centre is often the chest or a limb, and on many
bodies no curve joint, nor bone, passes near the pelvis at all, so no rule that picks a curve joint
will do. A small learned head over the joint selector's last hidden states (select.py) says where
the root is: a softmax over the curve joints whose weighted mean, plus a short offset read from
the joints it weighs, is the root, so that it reaches roots off the curve too. The states do not
say well where the legs meet, so each joint's place in the curve's tree (`joint_structure`) is
appended to them. A second stage then moves the root by what the surface round it shows (where
the legs leave the trunk), as the landmarks' surface stage moves theirs (landmark_surface.py). The
selected skeleton is then rooted there: at its joint there, or at a new joint where none is close.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import dijkstra

from rigcli.geometry import nearest_segments
from rigcli.models import ModelConfig, read_arrays, under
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

    hidden: int = 128
    snap: float = 0.03


@dataclass
class RootSurfaceConfig(ModelConfig):
    """The root's surface stage: it reads at most `count` of the selector's cloud points within
    each of `near` and `far` of the root (in the unit cube), along the curve's axes (`curve_axes`),
    and moves the root at most `reach` along each."""

    width: int = 128
    count: int = 128
    near: float = 0.1
    far: float = 0.3
    reach: float = 0.15


# The four ways the curve's axes are read, each horizontal one either way round: their main way has
# no head or tail, so the stage's move is the mean over them.
MIRRORS = np.array([[1, 1, 1], [-1, 1, 1], [1, -1, 1], [-1, -1, 1]], np.float64)


# A tip this low (a share of the curve's height) is a foot; a branch no higher than its junction by
# this share hangs from it.
FOOT, HANG = 0.1, 0.05
STRUCTURE = 16  # `joint_structure`'s features


def joint_structure(joints: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """`(J,STRUCTURE)` where each joint `(J,3)` of a curve skeleton of `bones` `(B,2)` (z up) sits
    in its tree, where an animator's root is the pelvis: the junction of the legs (a tip near the
    ground is a foot, a branch below a joint ending in one a leg). Lengths along the tree are shares
    of its longest path, heights of the curve's height. Per joint: its way to the highest joint and
    mean way to the feet; its degree (one-hot: none, 1, 2, more); its height, as a share and
    unscaled; the legs that hang from it / 2 and the feet it reaches never climbing / 4; whether two
    legs hang from it, and whether it is the lowest such; its place along the longest path (0 at an
    end, 1 in the middle); its farthest way to a joint; its way to a joint two legs hang from; the
    curve's feet / 4."""
    count = len(joints)
    height = joints[:, 2] - joints[:, 2].min()
    up = height / max(height.max(), 1e-6)
    degree = np.bincount(bones.ravel(), minlength=count)
    lengths = np.linalg.norm(joints[bones[:, 0]] - joints[bones[:, 1]], axis=1) + 1e-9  # a sparse graph drops zero lengths
    ends, others = np.concatenate([bones[:, 0], bones[:, 1]]), np.concatenate([bones[:, 1], bones[:, 0]])
    along, before = dijkstra(scipy.sparse.csr_matrix((np.tile(lengths, 2), (ends, others)), (count, count)),
                             directed=False, return_predecessors=True)
    along[~np.isfinite(along)] = 0
    # Per pair (j, k): the first joint after j on the way to k, and the highest joint on that way.
    hops = dijkstra(scipy.sparse.csr_matrix((np.ones(len(ends)), (ends, others)), (count, count)), directed=False)
    first, highest = np.full((count, count), -1), np.where(np.eye(count, dtype=bool), up[:, None], 0.0)
    for step in range(1, int(hops[np.isfinite(hops)].max()) + 1):
        source, target = np.nonzero(hops == step)
        previous = before[source, target]
        first[source, target] = target if step == 1 else first[source, previous]
        highest[source, target] = np.maximum(highest[source, previous], up[target])
    feet = (degree == 1) & (up < FOOT)
    climbless = (highest[:, feet] <= up[:, None] + HANG).sum(axis=1)
    branch = first[ends] == others[:, None]  # (2B,J): the joints beyond each bone from each end
    hanging = (np.where(branch, up, -np.inf).max(axis=1) <= up[ends] + HANG) & (branch & feet).any(axis=1)
    legs = np.bincount(ends, weights=hanging, minlength=count)
    longest = max(along.max(), 1e-6)
    start = along.max(axis=1).argmax()
    end = along[start].argmax()
    middle = 2 * np.minimum(along[start], along[end]) / np.maximum(along[start] + along[end], 1e-6)
    hips = legs >= 2
    to_hips = along[:, hips].min(axis=1) / longest if hips.any() else np.ones(count)
    lowest_hips = np.zeros(count)
    if hips.any():
        lowest_hips[np.flatnonzero(hips)[up[hips].argmin()]] = 1
    to_feet = along[:, feet].mean(axis=1) / longest if feet.any() else np.ones(count)
    return np.column_stack([
        along[:, up.argmax()] / longest, to_feet, np.eye(4)[np.minimum(degree, 3)], up, height, legs / 2,
        climbless / 4, hips, lowest_hips, middle, along.max(axis=1) / longest, to_hips, np.full(count, feet.sum() / 4),
    ]).astype(np.float32)


def curve_axes(joints: np.ndarray) -> np.ndarray:
    """`(3,3)` rows: the main horizontal way of a curve skeleton's joints `(J,3)` (z up: a quadruped's
    length, a biped's arms), the horizontal way across it, and up."""
    flat = joints[:, :2] - joints[:, :2].mean(axis=0)
    along = np.linalg.svd(flat, full_matrices=False)[2][0] if len(joints) > 1 else np.array([1.0, 0.0])
    along = np.array([along[0], along[1], 0.0])
    return np.stack([along, np.cross([0.0, 0.0, 1.0], along), [0.0, 0.0, 1.0]])


class RootSurface:
    """The trained surface stage as `rig` runs it: `RootSurfaceHead`'s forward pass (train_root.py) in numpy."""

    def __init__(self, config: RootSurfaceConfig, weights: Weights) -> None:
        self.config, self.weights = config, weights

    def moved(self, root: np.ndarray, cloud: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """`root` `(3,)` moved as the selector's `cloud` `(N,6)` round it says, read along the
        axes of the curve joints `joints` `(J,3)` (all in the paper's frame)."""
        from rigcli.skeleton.landmark_surface import BALLS, ball  # which reads landmarks.py, which reads this module

        rng, moves, curve = np.random.default_rng(0), [], curve_axes(joints)
        for mirror in MIRRORS:
            axes = curve * mirror[:, None]
            balls = [ball(cloud, root, axes, getattr(self.config, size), self.config.count, rng) for size in BALLS]
            moves.append(self.step(balls) @ axes)
        return root + np.mean(moves, axis=0)

    def step(self, balls: list[np.ndarray]) -> np.ndarray:
        """`(3,)` the move along the axes the `balls`' points `(n,6)` were read along."""
        from rigcli.skeleton.landmark_surface import BALLS, pooled_points

        pooled = np.concatenate([pooled_points(self.weights, size, points, self.config.width)
                                 for size, points in zip(BALLS, balls)])
        return self.config.reach * np.tanh(linear(self.weights, "out.2", gelu(linear(self.weights, "out.0", pooled))))


class RootFinder:
    """The trained root finder as `rig` runs it: `RootHead`'s forward pass (train_root.py) in numpy,
    and the `surface` stage that follows it, where the file has one."""

    def __init__(self, config: RootConfig, weights: Weights, surface: RootSurface | None = None) -> None:
        self.config, self.weights, self.surface = config, weights, surface

    def position(self, hidden: np.ndarray, curve: Skeleton, cloud: np.ndarray | None = None) -> np.ndarray:
        """`(3,)` the root of one curve skeleton `curve` (in the paper's frame), from its joints'
        selector states `hidden` `(J,width)`, in its frame; moved by the surface stage where the
        selector's `cloud` `(N,6)` (in that frame) is given."""
        inputs = np.concatenate([hidden, joint_structure(curve.joints, curve.bones)], axis=1)
        root = pointed(self.weights, inputs, curve.joints, self.config.offset)[0]
        if self.surface is None or cloud is None:
            return root
        return self.surface.moved(root, cloud, curve.joints)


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
    """The root finder of a checkpoint, as numpy (config inside; optimizer state ignored), with its surface stage where it has one."""
    weights, config = read_arrays(path, "root")
    surface = config.pop("surface", None)
    if surface is not None:
        surface = RootSurface(RootSurfaceConfig(**surface), under(weights, "surface."))
    return RootFinder(RootConfig(**config), {name: array for name, array in weights.items() if not name.startswith("surface.")},
                      surface)
