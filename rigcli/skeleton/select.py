"""Which of the curve skeleton's joints an artist would keep: a small learned selector.

The curve skeleton (geometric.py) finds every limb, but puts a joint wherever a branch bends or
runs long: more joints than artists place, and not quite where. This model learns which to keep: a
few self-attention layers over the curve skeleton's joints, each described by where it is and by
what the shape and the curve look like around it, say which joints to keep and how far to move
each towards where an artist would put it (curve joints sit on the solid's medial curve, at a tip's
very end or a junction's centre; artists put them an elbow's width off those).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from rigcli.models import ModelConfig, read_arrays
from rigcli.numpy_layers import Weights, block, gelu, layer_norm, linear
from rigcli.rig import Skeleton

# Neighbours of a joint among the surface points whose distances say how thick the body is there.
NEIGHBOURS = (1, 8, 32)
FEATURES = 4 + len(NEIGHBOURS) + 7
# The nearest surface points, with their normals, that the model reads around each joint: the
# shape there, which says where inside it an artist would put the joint.
PATCH = 32


@dataclass
class SelectorConfig(ModelConfig):
    """The selector's sizes, and three settings: a curve joint is a target when an artist's joint lies
    within `reach` (a sixteenth of the unit cube), and is moved at most that far along each axis; joints whose
    probability is above `threshold` are kept (the shipped value, so that training validates with
    it; `rig-train export --threshold` sets another, chosen on held-out artist rigs), but for those
    within `spacing` of a likelier kept joint."""

    layers: int = 4
    frequencies: int = 8
    reach: float = 0.0625
    threshold: float = 0.05
    spacing: float = 0.05


def joint_features(curve: Skeleton, cloud: np.ndarray) -> np.ndarray:
    """`(J,FEATURES)` for each curve joint: its degree (one-hot: none, 1, 2, more); its distances to
    the `NEIGHBOURS` nearest of the surface points `cloud` `(N,3+)`; its shortest and longest bone;
    the cosine of its bend when it is inside a branch; its distances along the curve to the nearest
    tip and junction; its distance from the centroid; and the curve's joint count / 50."""
    joints, bones = curve.joints, curve.bones
    count = len(joints)
    degree = np.bincount(bones.ravel(), minlength=count)
    thickness = cKDTree(cloud[:, :3]).query(joints, k=list(NEIGHBOURS))[0]
    lengths = np.linalg.norm(joints[bones[:, 0]] - joints[bones[:, 1]], axis=1)
    ends = np.concatenate([bones[:, 0], bones[:, 1]])
    shortest, longest = np.full(count, np.inf), np.zeros(count)
    np.minimum.at(shortest, ends, np.tile(lengths, 2))
    np.maximum.at(longest, ends, np.tile(lengths, 2))
    shortest[degree == 0] = 0.0
    bend = np.zeros(count)
    for joint in np.flatnonzero(degree == 2):
        first, second = joints[np.concatenate([bones[bones[:, 0] == joint, 1], bones[bones[:, 1] == joint, 0]])] - joints[joint]
        bend[joint] = first @ second / max(np.linalg.norm(first) * np.linalg.norm(second), 1e-9)
    graph = scipy.sparse.csr_matrix((np.tile(lengths, 2), (ends, np.concatenate([bones[:, 1], bones[:, 0]]))), (count, count))
    along = dijkstra(graph, directed=False)
    # 2 is beyond any path inside the unit cube's curve skeleton: "none there".
    to_tip = along[:, degree == 1].min(axis=1) if (degree == 1).any() else np.full(count, 2.0)
    to_junction = along[:, degree >= 3].min(axis=1) if (degree >= 3).any() else np.full(count, 2.0)
    centre = cloud[:, :3].mean(axis=0)
    return np.column_stack([
        np.eye(4)[np.minimum(degree, 3)], thickness, shortest, longest, bend, to_tip, to_junction,
        np.linalg.norm(joints - centre, axis=1), np.full(count, count / 50),
    ]).astype(np.float32)


def joint_patches(joints: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """`(J,6*PATCH)`: each joint's `PATCH` nearest points of `cloud` `(N,6)`, each the way from the
    joint to it and its normal. They turn with the shape, unlike `joint_features`."""
    nearest = cKDTree(cloud[:, :3]).query(joints, k=PATCH)[1]
    patches = cloud[nearest].copy()
    patches[..., :3] -= joints[:, None]
    return patches.reshape(len(joints), -1).astype(np.float32)


def keep_mask(probabilities: np.ndarray, joints: np.ndarray, threshold: float, spacing: float) -> np.ndarray:
    """`(J,)` True for the joints of `joints` `(J,3)` whose keep probability is above `threshold` and
    that lie no nearer than `spacing` to a likelier kept one (artists put one joint where the curve
    skeleton may put several), and at least the two likeliest: a blob's one kept joint would leave
    no bone to skin it with."""
    keep = np.zeros(len(joints), bool)
    for joint in np.argsort(-probabilities):
        if probabilities[joint] > threshold and not (np.linalg.norm(joints[keep] - joints[joint], axis=1) < spacing).any():
            keep[joint] = True
    if keep.sum() < 2:
        keep[np.argsort(probabilities)[-2:]] = True
    return keep


def prune(skeleton: Skeleton, keep: np.ndarray) -> Skeleton:
    """The skeleton kept to the joints `keep` `(J,)` marks and its root; a dropped joint's children
    hang from its nearest kept ancestor."""
    keep = np.array(keep, bool)
    keep[skeleton.root] = True
    index = np.cumsum(keep) - 1
    parents = []
    for joint in np.flatnonzero(keep):
        parent = skeleton.parents[joint]
        while parent >= 0 and not keep[parent]:
            parent = skeleton.parents[parent]
        parents.append(index[parent] if parent >= 0 else -1)
    return Skeleton(skeleton.joints[keep], np.array(parents), tuple(np.array(skeleton.names)[keep]))


def move_and_keep(curve: Skeleton, probabilities: np.ndarray, moves: np.ndarray, config: SelectorConfig) -> Skeleton:
    """The curve skeleton, each joint moved, kept to the joints `keep_mask` marks at the `config`'s
    threshold and spacing, and its root."""
    moved = Skeleton(curve.joints + moves, curve.parents, curve.names)
    return prune(moved, keep_mask(probabilities, moved.joints, config.threshold, config.spacing))


def joint_inputs(model: Selector, curve: Skeleton, cloud: np.ndarray, seed: int = 0) -> tuple[np.ndarray, ...]:
    """What the model reads of each curve joint: its position about the cloud's centroid,
    `joint_patches` and `joint_features`. A cloud `(N,6)` with more points than the model was
    trained on is subsampled to that many."""
    if len(cloud) > model.config.points:
        cloud = cloud[np.random.default_rng(seed).choice(len(cloud), model.config.points, replace=False)]
    return curve.joints - cloud[:, :3].mean(axis=0), joint_patches(curve.joints, cloud), joint_features(curve, cloud)


def turned_inputs(positions: np.ndarray, patches: np.ndarray, features: np.ndarray, turn: np.ndarray) -> tuple[np.ndarray, ...]:
    """`joint_inputs` of the body turned by `turn` `(3,3)` about the cloud's centroid (the features do not turn)."""
    turned = (patches.reshape(len(patches), -1, 3) @ turn.T).reshape(patches.shape)
    return positions @ turn.T, turned, features


class Selector:
    """The trained selector as `rig` runs it: `JointSelector`'s forward pass (selector_net.py) in
    numpy over its weights, so that rigging never imports torch."""

    def __init__(self, config: SelectorConfig, weights: Weights) -> None:
        self.config, self.weights = config, weights
        self.frequencies = np.pi * 2.0 ** np.arange(config.frequencies)

    def hidden(self, positions: np.ndarray, patches: np.ndarray, features: np.ndarray) -> np.ndarray:
        """`(J,width)` each joint's last hidden state, normed as the head reads it (the root finder
        reads it too, root.py), from the joints' positions about the cloud's centroid,
        `joint_patches` and `joint_features`; of several curves' inputs `(C,J,.)` at once, `(C,J,width)`."""
        shape = positions.shape[:-1]
        # The curves' joints end to end: one matrix product per layer for them all.
        positions, patches, features = (a.reshape(-1, a.shape[-1]) for a in (positions, patches, features))
        weights, reach = self.weights, self.config.reach
        patches = patches.reshape(len(patches), -1, 6).astype(np.float32)
        patches = np.concatenate([patches[..., :3] / reach, patches[..., 3:]], axis=-1)
        angles = (positions[..., None] * self.frequencies).reshape(len(positions), -1)
        x = linear(weights, "embed", np.concatenate([positions, np.sin(angles), np.cos(angles), features], axis=-1))
        x = x + linear(weights, "patch.2", gelu(linear(weights, "patch.0", patches))).max(axis=1)
        for layer in range(self.config.layers):
            x = block(weights, f"blocks.{layer}", x, self.config.heads, shape[-1])
        return layer_norm(self.weights, "head.0", x).reshape(*shape, -1)

    def decide(self, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`(J,)` how likely each joint of one curve is to be kept, and `(J,3)` how far to move it,
        from the joints' `hidden` states."""
        out = linear(self.weights, "head.1", hidden).astype(np.float64)
        return 1 / (1 + np.exp(-out[:, 0])), self.config.reach * np.tanh(out[:, 1:])

    def digest(self) -> str:
        """A short fingerprint of the weights that make the hidden states, by which a head over them
        (root.py) knows the selector it was trained on; a new last layer (`head.1`) keeps it."""
        trunk = sorted(name for name in self.weights if not name.startswith("head.1."))
        return hashlib.sha256(b"".join(self.weights[name].tobytes() for name in trunk)).hexdigest()[:16]


def load_selector(path: str | os.PathLike) -> Selector:
    """The selector of a checkpoint, as numpy (config inside; optimizer state ignored)."""
    weights, config = read_arrays(path, "selector")
    return Selector(SelectorConfig(**config), weights)
