"""A learned correction of the bone heat prior (heat.py), run in numpy at rig time.

Each vertex keeps the `CANDIDATES` bones the prior weights most; everything else gets 0, as artists
weight a vertex to a few bones. A small MLP reads, for each candidate, how the prior weights it and
how the vertex lies to the bone (distance, place along it, the way its normal faces, the bone's length
and place in the tree, how the vertex's whole part is weighted), and says how much more or less it
should weigh: the weights are the softmax over the candidates of the prior's log plus that correction.
A second pass does the same from the first one's weights, also reading how the first weighted the
vertex's whole connected part, as artists often give a rigid part one bone or one blend; its weights
are floored at `FLOOR`. With zero corrections the weights are the prior's (but for the floor), so the
model only learns where artists differ from bone heat.
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse

from rigcli.models import read_arrays, refiner_path
from rigcli.numpy_layers import Weights, gelu, linear, softmax
from rigcli.rig import Skeleton
from rigcli.skinning.heat import Solid, Surface, bone_heat, sparse_rows

# Bones a vertex may be weighted to: artists' vertices have at most 4, the floor keeps fewer.
CANDIDATES = 6
# Influences below this share of a vertex's strongest are dropped. Lower than the prior's floor: the
# refined weights' small influences are more often the artist's (chosen on data/rigged, see the card).
FLOOR = 0.03
FEATURES = 15
# The feature that says how much of the mesh the vertex's connected part is (0 for a one-part mesh).
PART_SIZE = 14
# Features the second pass adds: the first pass's log weight of the candidate, and its mean weight
# over the vertex's part (absolute, and over the part's strongest candidate's).
CONTEXT = 3
# Weights below this count as this in their log: the heat reaches every bone a little.
FAINTEST = 1e-6


@dataclass
class RefinerConfig:
    candidates: int = CANDIDATES
    width: int = 16

    def to_dict(self) -> dict:
        return asdict(self)


def candidate_features(surface: Surface, heads: np.ndarray, tails: np.ndarray, parents: np.ndarray,
                       prior: np.ndarray, count: int = CANDIDATES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each welded vertex's `count` candidate bones `(V,K)`, the strongest in `prior` `(V,J)` first
    (bones past J repeat the last and are masked); `(V,K,FEATURES)` what the model reads of each; and
    `(V,K)` whether each candidate is a real one."""
    points, (vertex_count, joint_count) = surface.vertices, prior.shape
    order = np.argsort(-prior, axis=1, kind="stable")[:, :count] if joint_count <= count else strongest(prior, count)
    real = np.broadcast_to(np.arange(count) < joint_count, (vertex_count, count))
    candidates = np.pad(order, ((0, 0), (0, count - order.shape[1])), mode="edge")
    weight = np.take_along_axis(prior, candidates, axis=1)

    head, tail = heads[candidates], tails[candidates]
    direction = tail - head
    length = np.linalg.norm(direction, axis=-1)
    along = ((points[:, None] - head) * direction).sum(axis=-1) / np.maximum(length**2, 1e-12)
    away = points[:, None] - (head + along.clip(0.0, 1.0)[..., None] * direction)
    distance = np.maximum(np.linalg.norm(away, axis=-1), 1e-4)
    facing = (away * surface.normals[:, None]).sum(axis=-1) / distance

    depth = tree_depths(parents)
    children = np.bincount(parents[parents >= 0], minlength=len(parents))[candidates]
    top = candidates[:, :1]
    # How the vertex's whole connected part is weighted: a rigid piece is often one bone's alone.
    part = surface.parts
    part_share = part_means(part, prior)
    part_weight = np.take_along_axis(part_share, candidates, axis=1)

    features = np.stack([
        real,
        np.log(np.maximum(weight, FAINTEST)),
        weight / np.maximum(weight[:, :1], 1e-12),
        part_weight / np.maximum(part_share.max(axis=1, keepdims=True), 1e-12),
        10 * distance,
        np.log(distance / distance.min(axis=1, keepdims=True)),
        along.clip(-0.5, 1.5),
        facing,
        np.log(np.maximum(length, 1e-3)),
        np.log(distance / np.maximum(length, 1e-3)).clip(-5, 5),
        depth[candidates] / max(depth.max(), 1),
        children == 0,
        parents[top] == candidates,
        parents[candidates] == top,
        np.broadcast_to(np.log(np.bincount(part)[part] / vertex_count)[:, None], (vertex_count, count)),
    ], axis=-1)
    return candidates, np.where(real[..., None], features, 0).astype(np.float32), real


def context_features(parts: np.ndarray, candidates: np.ndarray, real: np.ndarray, shares: np.ndarray,
                     joint_count: int) -> np.ndarray:
    """`(V,K,CONTEXT)` what the second pass reads of the first's `shares` `(V,K)` of each candidate."""
    # Each real candidate's (part, bone) pair, summed over the part: as `part_means`, without the (V,J) weights.
    pair = parts[:, None] * joint_count + candidates
    totals = np.bincount(pair[real], shares[real], minlength=(parts.max() + 1) * joint_count)
    part_share = totals[pair] / np.bincount(parts)[parts][:, None] * real
    context = np.stack([np.log(np.maximum(shares, FAINTEST)), part_share,
                        part_share / np.maximum(part_share.max(axis=1, keepdims=True), 1e-12)], axis=-1)
    return np.where(real[..., None], context, 0).astype(np.float32)


def part_means(parts: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """`(V,J)` the mean of `weights` `(V,J)` over each vertex's connected part (`parts` `(V,)`)."""
    members = scipy.sparse.csr_matrix((np.ones(len(parts)), (parts, np.arange(len(parts)))))
    return np.asarray(members @ weights)[parts] / np.bincount(parts)[parts][:, None]


def strongest(prior: np.ndarray, count: int) -> np.ndarray:
    """`(V,count)` the columns of each row's `count` largest, the largest first."""
    order = np.argpartition(-prior, count - 1, axis=1)[:, :count]
    return np.take_along_axis(order, np.argsort(-np.take_along_axis(prior, order, axis=1), axis=1, kind="stable"), axis=1)


def tree_depths(parents: np.ndarray) -> np.ndarray:
    """`(J,)` each joint's number of ancestors."""
    depth = np.zeros(len(parents), int)
    for joint in range(len(parents)):
        walker = joint
        while parents[walker] >= 0:
            walker, depth[joint] = parents[walker], depth[joint] + 1
    return depth


class Refiner:
    """The trained corrections (refiner_net.py's `RefinerNet` weights), run in numpy."""

    def __init__(self, weights: Weights, config: RefinerConfig) -> None:
        self.weights, self.config = weights, config

    def corrections(self, name: str, features: np.ndarray) -> np.ndarray:
        """`(V,K)` pass `name`'s ("first" or "second") logit corrections for its features `(V,K,F)`."""
        w = self.weights
        hidden = gelu(linear(w, f"{name}.mlp.0", (features - w[f"{name}.mean"]) / w[f"{name}.std"]))
        return linear(w, f"{name}.mlp.2", hidden)[..., 0]

    def __call__(self, vertices: np.ndarray, faces: np.ndarray, skeleton: Skeleton,
                 solid: Solid | None = None) -> np.ndarray:
        """`(V,J)` float32 skinning weights, as `skinning_prior`'s but corrected."""
        surface, heads, tails, prior = bone_heat(vertices, faces, skeleton, solid)
        candidates, features, real = candidate_features(surface, heads, tails, skeleton.parents, prior,
                                                        self.config.candidates)
        first = candidate_shares(features[..., 1], real, self.corrections("first", features))
        context = context_features(surface.parts, candidates, real, first, len(skeleton))
        second = candidate_shares(context[..., 0], real,
                                  self.corrections("second", np.concatenate([features, context], axis=-1)))
        weights = on_bones(candidates, real, sparse_rows(second, FLOOR), len(skeleton))
        return weights[surface.vertex_of].astype(np.float32)


def on_bones(candidates: np.ndarray, real: np.ndarray, shares: np.ndarray, joint_count: int) -> np.ndarray:
    """`(V,J)` weights: `shares` `(V,K)` on each vertex's real candidate bones, 0 elsewhere (padding
    repeats a real candidate, which must keep its share)."""
    weights = np.zeros((len(candidates), joint_count))
    rows = np.broadcast_to(np.arange(len(candidates))[:, None], candidates.shape)
    weights[rows[real], candidates[real]] = shares[real]
    return weights


def candidate_shares(log_weights: np.ndarray, real: np.ndarray, corrections: np.ndarray) -> np.ndarray:
    """`(V,K)` the softmax over the real candidates of `log_weights + corrections`."""
    return softmax(np.where(real, log_weights + corrections, -np.inf))


def load_refiner(path: str | os.PathLike) -> Refiner:
    weights, config = read_arrays(path, "refiner")
    return Refiner(weights, RefinerConfig(**config))


@functools.cache
def shipped_refiner() -> Refiner | None:
    """The shipped refiner, read once a process (a batch worker rigs many meshes); None where none is
    installed, and the prior is the weights (said once, as the weights are then bone heat's alone)."""
    if not refiner_path().is_file():
        logging.getLogger("rigcli").warning("no skinning refiner is installed (%s is missing): "
                                            "the weights are bone heat's alone", refiner_path())
        return None
    return load_refiner(refiner_path())
