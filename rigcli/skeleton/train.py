"""Training the skeleton transformer on dataset shards: batches, augmentation, validation.

Shards hold each sample's points, mesh and skeleton in one Y-up unit cube (see rigcli/data/build.py);
here they move into the paper's frame, are augmented as the paper does (rotation about the
vertical, scale, shift), and become token sequences in the chosen ordering.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rigcli.data.dataset import is_held_out, iter_samples
from rigcli.eval.skeleton import cd_b2b, cd_j2b, cd_j2j
from rigcli.errors import SkeletonError
from rigcli.rig import Skeleton
from rigcli.skeleton.frames import to_paper_frame, turn_about_vertical
from rigcli.skeleton.generate import tokens_to_skeleton
from rigcli.skeleton.model import SkeletonModelConfig, SkeletonTransformer
from rigcli.skeleton.tokens import PAD, encode, with_markers
from rigcli.training import TrainConfig, train


@dataclass(frozen=True)
class Example:
    """What the skeleton model learns from: a shard sample's points `(N,6)` and skeleton, in their
    shared Y-up unit cube (the mesh and weights stay on disk: a few GB for a 6k-sample build)."""

    points: np.ndarray
    skeleton: Skeleton
    uuid: str


def paper_frame(example: Example) -> tuple[np.ndarray, Skeleton]:
    """The example's points with normals `(N,6)` and skeleton, in the paper's Z-up unit cube."""
    skeleton = example.skeleton
    return to_paper_frame(example.points), Skeleton(to_paper_frame(skeleton.joints), skeleton.parents, skeleton.names)


def augment(points: np.ndarray, joints: np.ndarray, rng: np.random.Generator,
            max_turn: float = 180.0) -> tuple[np.ndarray, np.ndarray]:
    """Turn about the vertical (z) by up to `max_turn` degrees either way, refit to the unit cube,
    then shrink and shift inside it."""
    turn = turn_about_vertical(rng.uniform(-max_turn, max_turn))
    xyz, normals, joints = points[:, :3] @ turn.T, points[:, 3:] @ turn.T, joints @ turn.T
    low, high = xyz.min(axis=0), xyz.max(axis=0)
    scale = rng.uniform(0.8, 1.0) / (high - low).max()
    shift = rng.uniform(-1, 1, size=3) * (0.5 - scale * (high - low) / 2)
    center = (low + high) / 2
    return np.concatenate([(xyz - center) * scale + shift, normals], axis=1), (joints - center) * scale + shift


def make_batch(samples: list[Example], ordering: str, point_count: int, augmented: bool, max_turn: float = 180.0):
    """A function drawing `(points (B,P,6), tokens (B,T))` batches from a torch generator."""

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, torch.Tensor]:
        rng = np.random.default_rng(int(torch.randint(2**62, (1,), generator=generator)))
        points, sequences = [], []
        for index in rng.integers(0, len(samples), size=size):
            cloud, skeleton = paper_frame(samples[index])
            cloud = cloud[rng.choice(len(cloud), size=point_count, replace=False)]
            joints = skeleton.joints
            if augmented:
                cloud, joints = augment(cloud, joints, rng, max_turn)
            points.append(cloud)
            sequences.append(with_markers(encode(Skeleton(joints, skeleton.parents, skeleton.names), ordering)))
        tokens = np.full((size, max(map(len, sequences))), PAD)
        for row, sequence in zip(tokens, sequences):
            row[: len(sequence)] = sequence
        return torch.tensor(np.stack(points), dtype=torch.float32), torch.tensor(tokens)

    return batch


def validation(samples: list[Example], ordering: str, point_count: int, generated: int):
    """A function scoring a model: mean loss on every held-out sample, CD metrics on `generated`."""
    draw = make_batch(samples, ordering, point_count, augmented=False)

    def validate(model: SkeletonTransformer) -> dict[str, float]:
        device = next(model.parameters()).device
        with torch.no_grad():
            losses = [model(*(t.to(device) for t in draw(torch.Generator().manual_seed(i), 1))).item()
                      for i in range(len(samples))]
        scores = {"loss": float(np.mean(losses)) if losses else float("nan")}
        distances, failed = [], 0
        for sample in samples[:generated]:
            cloud, truth = paper_frame(sample)
            tokens = model.generate(torch.tensor(cloud[:point_count], dtype=torch.float32, device=device))
            try:
                predicted = tokens_to_skeleton(tokens, ordering, cloud)
            except SkeletonError:
                failed += 1
                continue
            distances.append([100 * f(predicted, truth) for f in (cd_j2j, cd_j2b, cd_b2b)])
        if distances:
            scores.update(zip(("cd_j2j", "cd_j2b", "cd_b2b"), np.mean(distances, axis=0).tolist()))
        scores["failed"] = failed
        return scores

    return validate


def train_skeleton(
    data: Path,
    out: Path,
    ordering: str,
    model_config: SkeletonModelConfig,
    config: TrainConfig,
    device: str = "cpu",
    validation_percent: int = 3,
    generated: int = 32,
    exclude: tuple[str, ...] = (),
    init: Path | None = None,
    max_turn: float = 180.0,
) -> Path:
    """Train on every shard under `data` but samples whose id starts with an `exclude` prefix;
    returns the last checkpoint. `init` starts from another checkpoint's weights (of the same
    config), e.g. to fine-tune a spatial model into a hierarchical one, with a fresh optimizer.
    `max_turn` bounds the augmentation's turn about the vertical, in degrees."""
    samples = [
        Example(s.points, s.rig.skeleton, s.uuid) for s in iter_samples(data)
        if s.points is not None and len(s.rig.skeleton.bones) <= model_config.max_bones and not s.uuid.startswith(exclude)
    ]
    held_out = [s for s in samples if is_held_out(s.uuid, validation_percent)]
    training = [s for s in samples if not is_held_out(s.uuid, validation_percent)]
    if not training:
        raise SkeletonError(f"no usable training samples under {data}")
    torch.manual_seed(config.seed)
    return train(
        SkeletonTransformer(model_config),
        {"kind": "skeleton", "ordering": ordering, **model_config.to_dict()},
        make_batch(training, ordering, model_config.points, augmented=True, max_turn=max_turn),
        validation(held_out, ordering, model_config.points, generated),
        config,
        out,
        device,
        init=init,
    )
