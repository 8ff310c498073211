"""Skeletons as token sequences, as MagicArticulate writes them: 6 tokens per bone, 128 bins per axis
(the paper's grammar, kept for auto-regressive generators; `rig` numbers joints with order.py).

Joints are in the unit cube [-0.5, 0.5]^3 of the paper's frame, whose third axis (z) is vertical.
A bone is the quantized coordinates of its two joints; a sequence is its bones in one of two orders:

- spatial: joints sorted by z, then y, then x (ascending); each bone written lower joint index
  first; bones sorted by their lower, then their higher index.
- hierarchical: the same joint sort, then bones layer by layer from the root: each layer's bones
  grouped by parent (groups in ascending parent index), ascending child index within a group,
  each bone written parent first. The first three tokens are therefore the root.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rigcli.choices import ORDERINGS
from rigcli.rig import Skeleton

BINS = 128
# The markers an auto-regressive model writes around a sequence's coordinate tokens.
BOS, EOS = BINS, BINS + 1
TOKENS_PER_BONE = 6


def quantize(points: np.ndarray) -> np.ndarray:
    """Bin index in [0, 128) per coordinate of points in [-0.5, 0.5] (outside values are clamped)."""
    return np.clip(np.floor((np.asarray(points) + 0.5) * BINS), 0, BINS - 1).astype(np.int64)


def dequantize(bins: np.ndarray) -> np.ndarray:
    """The centre of each bin."""
    return (np.asarray(bins, np.float64) + 0.5) / BINS - 0.5


def encode(skeleton: Skeleton, ordering: str = "spatial") -> np.ndarray:
    """`(6B,)` coordinate tokens of a skeleton in the unit cube (no `<bos>`/`<eos>`)."""
    bins = quantize(skeleton.joints)
    # Sort joints by z, then y, then x of their bins; ties keep the skeleton's joint order.
    order = np.lexsort((np.arange(len(bins)), bins[:, 0], bins[:, 1], bins[:, 2]))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    parents = np.full(len(order), -1)
    has_parent = skeleton.parents >= 0
    parents[rank[has_parent]] = rank[skeleton.parents[has_parent]]
    if ordering == "spatial":
        bones = spatial_bones(parents)
    elif ordering == "hier":
        bones = hierarchical_bones(parents)
    else:
        raise ValueError(f"unknown ordering {ordering!r}; choose from {ORDERINGS}")
    return bins[order][bones].reshape(-1)


def spatial_bones(parents: np.ndarray) -> np.ndarray:
    """`(B,2)` bones of sorted joints, each (lower, higher) index, sorted by lower then higher."""
    child = np.flatnonzero(parents >= 0)
    bones = np.sort(np.stack([parents[child], child], axis=1), axis=1)
    return bones[np.lexsort((bones[:, 1], bones[:, 0]))]


def hierarchical_bones(parents: np.ndarray) -> np.ndarray:
    """`(B,2)` (parent, child) bones of sorted joints, layer by layer from the root."""
    bones = []
    layer = [int(np.flatnonzero(parents < 0)[0])]
    while layer:
        next_layer = []
        for parent in sorted(layer):
            children = np.flatnonzero(parents == parent).tolist()
            bones += [(parent, c) for c in children]
            next_layer += children
        layer = next_layer
    return np.asarray(bones, np.int64).reshape(-1, 2)


def decode(tokens: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Raw joints `(J,3)` and bones `(B,2)` from coordinate tokens; joints sharing bins are one joint.

    Markers and a trailing incomplete bone are ignored. The first bone's first joint is joint 0.
    The result may still be a graph with loops or pieces: `postprocess` makes it a skeleton.
    """
    tokens = np.asarray([t for t in tokens if t < BINS], np.int64)
    tokens = tokens[: len(tokens) // TOKENS_PER_BONE * TOKENS_PER_BONE].reshape(-1, 2, 3)
    ends = tokens.reshape(-1, 3)
    unique, first, inverse = np.unique(ends, axis=0, return_index=True, return_inverse=True)
    # Number joints by first appearance, so the sequence's opening joint is joint 0.
    appearance = np.argsort(np.argsort(first))
    joints = np.empty((len(unique), 3))
    joints[appearance] = dequantize(unique)
    return joints, appearance[inverse.reshape(-1)].reshape(-1, 2)

