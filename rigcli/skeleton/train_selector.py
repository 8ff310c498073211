"""Training the joint selector (select.py) on dataset shards.

Each sample becomes its mesh's curve skeleton, the features of its joints and, for each joint, the
way to the nearest of the sample's own joints; a joint is a target when that is within the config's
reach, and then that way is the move it should make. The curve skeletons are cached in the run
folder, so that a second run on the same shards skips making them.
"""

from __future__ import annotations

import logging
import re
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree

from rigcli.data.dataset import is_held_out, iter_samples
from rigcli.errors import SkeletonError
from rigcli.eval.skeleton import chamfer
from rigcli.rig import Skeleton, default_names
from rigcli.skeleton.frames import to_paper_frame, turn_about_vertical
from rigcli.skeleton.geometric import geometric_skeleton
from rigcli.skeleton.select import SelectorConfig, joint_features, joint_patches, move_and_keep
from rigcli.skeleton.selector_net import JointSelector, pad, predict
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

# Posed copies of a rig (build.py) are scored by their source alone.
POSED = re.compile(r"_pose\d+$")


@dataclass(frozen=True)
class CurveExample:
    """A sample's curve skeleton and cloud centroid in the paper's frame, its joints' patches
    and features, the ways `(J,3)` from them to the nearest of the sample's own joints, and those
    joints."""

    curve: Skeleton
    centre: np.ndarray
    patches: np.ndarray
    features: np.ndarray
    ways: np.ndarray
    truth: np.ndarray
    uuid: str


def curve_joints(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The curve skeleton's joints and parents (a picklable result for the worker processes)."""
    curve = geometric_skeleton(vertices, faces)
    return curve.joints, curve.parents


def load_curve_examples(data: Path, exclude: tuple[str, ...], points: int, cache: Path) -> list[CurveExample]:
    """The samples under `data` as `CurveExample`s, their curve skeletons read from `cache` (by
    sample id) or computed on two processes and added there."""
    curves = torch.load(cache, weights_only=False) if cache.exists() else {}
    rng = np.random.default_rng(0)
    loaded, missing = [], {}  # only what is needed: a 6k-sample build's weights alone are several GB
    for sample in iter_samples(data):
        if sample.points is None or sample.uuid.startswith(exclude):
            continue
        cloud = sample.points[rng.choice(len(sample.points), min(points, len(sample.points)), replace=False)]
        loaded.append((sample.uuid, to_paper_frame(cloud), to_paper_frame(sample.rig.skeleton.joints)))
        if sample.uuid not in curves:
            missing[sample.uuid] = (sample.rig.mesh.vertices, sample.rig.mesh.faces)
    if missing:
        log.info("computing curve skeletons for %d samples", len(missing))
        with ProcessPoolExecutor(2) as pool:
            curves.update(zip(missing, pool.map(curve_joints, *zip(*missing.values()), chunksize=8)))
        torch.save(curves, cache)
    examples = []
    for uuid, cloud, truth in loaded:
        joints, parents = curves[uuid]
        curve = Skeleton(to_paper_frame(joints), parents, default_names(len(joints)))
        nearest = cKDTree(truth).query(curve.joints)[1]
        examples.append(CurveExample(curve, cloud[:, :3].mean(axis=0), joint_patches(curve.joints, cloud),
                                     joint_features(curve, cloud), truth[nearest] - curve.joints, truth, uuid))
    return examples


def make_batch(examples: list[CurveExample]):
    """A function drawing `(positions, patches, features, ways, mask)` batches, each curve
    turned about the vertical at random (its positions, patches and ways with it)."""

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        rng = np.random.default_rng(int(torch.randint(2**62, (1,), generator=generator)))
        chosen = [examples[i] for i in rng.integers(0, len(examples), size=size)]
        turns = [turn_about_vertical(angle) for angle in rng.uniform(-180, 180, size)]
        turned = lambda vectors, turn: (vectors.reshape(len(vectors), -1, 3) @ turn.T).reshape(len(vectors), -1)
        return pad([[turned(e.curve.joints - e.centre, t) for e, t in zip(chosen, turns)],
                       [turned(e.patches, t) for e, t in zip(chosen, turns)],
                       [e.features for e in chosen],
                       [turned(e.ways, t) for e, t in zip(chosen, turns)]])

    return batch


def selection_loss(model: JointSelector, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """Binary cross-entropy of keeping each real (unpadded) joint, plus the smooth L1 distance, in
    reaches, from each target joint's move to its way."""
    positions, patches, features, ways, mask = inputs
    logits, moves = model(positions, patches, features, mask)
    reach = model.config.reach
    return keep_and_move_loss(logits, moves, ways, mask & (ways.norm(dim=-1) < reach), mask, reach)


def keep_and_move_loss(logits: torch.Tensor, moves: torch.Tensor, ways: torch.Tensor, targets: torch.Tensor,
                       mask: torch.Tensor, reach: float) -> torch.Tensor:
    """`selection_loss` from the joints' keep `logits` `(B,J)` and `moves` `(B,J,3)`, their `ways`
    `(B,J,3)`, which of them are `targets` `(B,J)`, and the `mask` of real joints."""
    keeping = F.binary_cross_entropy_with_logits(logits[mask].float(), targets[mask].float())
    moving = F.smooth_l1_loss(moves[targets].float() / reach, ways[targets] / reach) if targets.any() else 0.0
    return keeping + moving


def validation(examples: list[CurveExample]):
    """A function scoring a selector on held-out rigs (posed copies left out): its loss, and CD-J2J
    x100 in the sample's unit cube of the joints it selects at its own threshold and spacing (the
    ones that ship) next to the whole curve skeleton's."""
    examples = [e for e in examples if not POSED.search(e.uuid) and len(e.curve) > 1]
    batch = make_batch(examples)

    def validate(model: JointSelector) -> dict[str, float]:
        device = next(model.parameters()).device
        with torch.no_grad():
            losses = [selection_loss(model, [t.to(device) for t in batch(torch.Generator().manual_seed(i), 16)]).item()
                      for i in range(8 if examples else 0)]
        scores = {"loss": float(np.mean(losses))} if losses else {}
        selected, whole, counts = [], [], []
        for example in examples:
            predicted = predict(model, example.curve.joints - example.centre, example.patches, example.features)
            try:
                pruned_curve = move_and_keep(example.curve, *predicted, model.config)
            except SkeletonError:
                continue
            selected.append(100 * chamfer(pruned_curve.joints, example.truth))
            whole.append(100 * chamfer(example.curve.joints, example.truth))
            counts.append((len(pruned_curve), len(example.curve)))
        if selected:
            scores.update(cd_j2j=float(np.mean(selected)), curve_cd_j2j=float(np.mean(whole)),
                          joints=float(np.mean(counts, axis=0)[0]), curve_joints=float(np.mean(counts, axis=0)[1]))
        return scores

    return validate


def train_selector(data: Path, out: Path, model_config: SelectorConfig, config: TrainConfig, device: str = "cpu",
                   validation_percent: int = 20, exclude: tuple[str, ...] = (), init: Path | None = None) -> Path:
    """Train on every shard under `data` but samples whose id starts with an `exclude` prefix and the
    `validation_percent` held out (by source model); returns the last checkpoint."""
    out.mkdir(parents=True, exist_ok=True)
    examples = load_curve_examples(data, exclude, model_config.points, out / "curves.pt")
    held_out = [e for e in examples if is_held_out(e.uuid, validation_percent)]
    training = [e for e in examples if not is_held_out(e.uuid, validation_percent)]
    if not training:
        raise SkeletonError(f"no usable training samples under {data}")
    torch.manual_seed(config.seed)
    return train(JointSelector(model_config), {"kind": "selector", **model_config.to_dict()}, make_batch(training),
                 validation(held_out), config, out, device, objective=selection_loss, init=init)
