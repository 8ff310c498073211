"""Training the skeleton transformer on dataset shards: batches, augmentation, validation.

Shards hold each sample's points, mesh and skeleton in one Y-up unit cube (see rigcli/data/build.py);
here they move into the paper's frame, are augmented as the paper does (rotation about the
vertical, scale, shift), and become token sequences in the chosen ordering.
"""

from __future__ import annotations

import itertools
import logging
import zlib
from concurrent.futures import ProcessPoolExecutor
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
from rigcli.skeleton.prior import geometric_prior
from rigcli.skeleton.tokens import PAD, encode, with_markers
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")


@dataclass(frozen=True)
class Example:
    """What the skeleton model learns from: a shard sample's points `(N,6)`, skeleton and, for a
    guided model, prior bones `(prior_bones,6)`, in their shared Y-up unit cube (the mesh and
    weights stay on disk: a few GB for a 6k-sample build)."""

    points: np.ndarray
    skeleton: Skeleton
    uuid: str
    prior: np.ndarray | None = None


def paper_frame(example: Example) -> tuple[np.ndarray, Skeleton, np.ndarray | None]:
    """The example's points with normals `(N,6)`, skeleton and prior, in the paper's Z-up unit cube."""
    skeleton = example.skeleton
    prior = None if example.prior is None else to_paper_frame(example.prior)
    return (to_paper_frame(example.points), Skeleton(to_paper_frame(skeleton.joints), skeleton.parents, skeleton.names),
            prior)


def load_examples(data: Path, max_bones: int, exclude: tuple[str, ...], prior_bones: int, cache: Path) -> list[Example]:
    """The usable samples under `data`, with their curve-skeleton priors when `prior_bones` > 0:
    read from `cache` (by sample id), and computed and added there for the samples it lacks (a
    tenth of a second a model, on two processes), as when a run folder is reused with more data."""
    priors = torch.load(cache, weights_only=False) if prior_bones and cache.exists() else {}
    examples, missing = [], {}
    for s in iter_samples(data):
        if s.points is not None and len(s.rig.skeleton.bones) <= max_bones and not s.uuid.startswith(exclude):
            examples.append(Example(s.points, s.rig.skeleton, s.uuid))
            if prior_bones and s.uuid not in priors:
                missing[s.uuid] = (s.rig.mesh.vertices, s.rig.mesh.faces)
    if not prior_bones:
        return examples
    if missing:
        log.info("computing curve-skeleton priors for %d samples", len(missing))
        with ProcessPoolExecutor(2) as pool:
            computed = pool.map(geometric_prior, *zip(*missing.values()), itertools.repeat(prior_bones), chunksize=8)
            priors.update((uuid, prior.astype(np.float32)) for uuid, prior in zip(missing, computed))
        torch.save(priors, cache)
    return [Example(e.points, e.skeleton, e.uuid, priors[e.uuid]) for e in examples]


def augment(points: np.ndarray, joints: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Turn about the vertical (z) at random, refit to the unit cube, then shrink and shift inside
    it. `joints` `(..., 3)` are any points that move with the shape."""
    turn = turn_about_vertical(rng.uniform(-180, 180))
    xyz, normals, joints = points[:, :3] @ turn.T, points[:, 3:] @ turn.T, joints @ turn.T
    low, high = xyz.min(axis=0), xyz.max(axis=0)
    scale = rng.uniform(0.8, 1.0) / (high - low).max()
    shift = rng.uniform(-1, 1, size=3) * (0.5 - scale * (high - low) / 2)
    center = (low + high) / 2
    return np.concatenate([(xyz - center) * scale + shift, normals], axis=1), (joints - center) * scale + shift


def make_batch(samples: list[Example], ordering: str, point_count: int, augmented: bool):
    """A function drawing `(points (B,P,6), tokens (B,T))` batches from a torch generator, and
    `prior (B,prior_bones,6)` after them when the examples have priors."""

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        rng = np.random.default_rng(int(torch.randint(2**62, (1,), generator=generator)))
        return tensors([samples[i] for i in rng.integers(0, len(samples), size=size)], ordering, point_count,
                       augmented, rng)

    return batch


def tensors(chosen: list[Example], ordering: str, point_count: int, augmented: bool,
            rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
    """The batch of `make_batch` made of the `chosen` examples, each cloud subsampled (and augmented) by `rng`."""
    points, sequences, priors = [], [], []
    for example in chosen:
        cloud, skeleton, prior = paper_frame(example)
        cloud = cloud[rng.choice(len(cloud), size=point_count, replace=False)]
        # The joints, then the prior's bone ends: they move with the cloud.
        moving = skeleton.joints if prior is None else np.vstack([skeleton.joints, prior.reshape(-1, 3)])
        if augmented:
            cloud, moving = augment(cloud, moving, rng)
        points.append(cloud)
        joints = moving[: len(skeleton)]
        sequences.append(with_markers(encode(Skeleton(joints, skeleton.parents, skeleton.names), ordering)))
        priors.append(moving[len(skeleton) :].reshape(-1, 6))
    tokens = np.full((len(chosen), max(map(len, sequences))), PAD)
    for row, sequence in zip(tokens, sequences):
        row[: len(sequence)] = sequence
    inputs = torch.tensor(np.stack(points), dtype=torch.float32), torch.tensor(tokens)
    return inputs if chosen[0].prior is None else (*inputs, torch.tensor(np.stack(priors), dtype=torch.float32))


def validation(samples: list[Example], ordering: str, point_count: int, generated: int):
    """A function scoring a model: mean loss over the held-out samples, each scored once; CD metrics
    on the first `generated`."""

    def validate(model: SkeletonTransformer) -> dict[str, float]:
        device = next(model.parameters()).device

        def loss(sample: Example) -> float:  # its points drawn by its id: the same whatever else is held out
            rng = np.random.default_rng(zlib.crc32(sample.uuid.encode()))
            return model(*(t.to(device) for t in tensors([sample], ordering, point_count, False, rng))).item()

        with torch.no_grad():
            losses = [loss(sample) for sample in samples]
        scores = {"loss": float(np.mean(losses)) if losses else float("nan")}
        distances, failed = [], 0
        for sample in samples[:generated]:
            cloud, truth, prior = paper_frame(sample)
            prior = None if prior is None else torch.tensor(prior, dtype=torch.float32, device=device)
            tokens = model.generate(torch.tensor(cloud[:point_count], dtype=torch.float32, device=device), prior)[0]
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
) -> Path:
    """Train on every shard under `data` but samples whose id starts with an `exclude` prefix;
    returns the last checkpoint. `init` starts from another checkpoint's weights (of the same
    config), e.g. to fine-tune a spatial model into a hierarchical one, with a fresh optimizer."""
    out.mkdir(parents=True, exist_ok=True)
    samples = load_examples(data, model_config.max_bones, exclude, model_config.prior_bones,
                            out / f"priors_{model_config.prior_bones}.pt")
    held_out = [s for s in samples if is_held_out(s.uuid, validation_percent)]
    training = [s for s in samples if not is_held_out(s.uuid, validation_percent)]
    if not training:
        raise SkeletonError(f"no usable training samples under {data}")
    torch.manual_seed(config.seed)
    return train(
        SkeletonTransformer(model_config),
        {"kind": "skeleton", "ordering": ordering, **model_config.to_dict()},
        make_batch(training, ordering, model_config.points, augmented=True),
        validation(held_out, ordering, model_config.points, generated),
        config,
        out,
        device,
        init=init,
    )
