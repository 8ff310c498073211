"""Training the skinning denoiser on dataset shards: examples with their priors, noised batches, validation.

Each shard sample becomes surface points carrying the artist's weights and the bone heat prior, both
copied from each point's nearest vertex (as the paper). Conditioning uses the ground-truth skeleton.
The schedule noises the weights here, on the data side; the denoiser only ever sees the result.
"""

from __future__ import annotations

import itertools
import logging
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.spatial
import torch
from scipy.spatial.transform import Rotation

from rigcli.data.dataset import is_held_out, iter_samples
from rigcli.errors import InputError
from rigcli.io.npz import Sample
from rigcli.skinning.diffusion import DDPMSchedule
from rigcli.skinning.heat import skinning_prior
from rigcli.skinning.model import POINT_COLUMNS, SkinningDenoiser, SkinningModelConfig
from rigcli.skinning.parts import part_features
from rigcli.skinning.predict import candidate_joints, sample_weights
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

STORED_POINTS = 4096  # per example: context and query points are drawn from these
QUERIES = 1024  # per example in a batch: where the clean weights are supervised


@dataclass(frozen=True)
class SkinExample:
    """Surface points `(P,POINT_COLUMNS)` (with normals and part features) with weights and prior
    `(P,J)` (float16), and the skeleton's joints `(J,3)` and parents `(J,)`, all in the sample's Y-up
    unit cube."""

    points: np.ndarray
    weights: np.ndarray
    prior: np.ndarray
    joints: np.ndarray
    parents: np.ndarray
    uuid: str


def skin_example(sample: Sample) -> SkinExample:
    """The sample's stored points with the part features, weights and prior of each one's nearest vertex."""
    rig = sample.rig
    weights = rig.weights.toarray() if hasattr(rig.weights, "toarray") else np.asarray(rig.weights)
    prior = skinning_prior(rig.mesh.vertices, rig.mesh.faces, rig.skeleton)
    rng = np.random.default_rng(zlib.crc32(sample.uuid.encode()))
    points = sample.points[rng.choice(len(sample.points), min(STORED_POINTS, len(sample.points)), replace=False)]
    nearest = scipy.spatial.cKDTree(rig.mesh.vertices).query(points[:, :3])[1]
    points = np.hstack([points, part_features(rig.mesh.vertices, rig.mesh.faces)[nearest]])
    return SkinExample(points.astype(np.float32), weights[nearest].astype(np.float16), prior[nearest].astype(np.float16),
                       rig.skeleton.joints.astype(np.float32), rig.skeleton.parents.copy(), sample.uuid)


def load_examples(data: Path, max_joints: int, exclude: tuple[str, ...], max_samples: int | None, cache: Path,
                  workers: int) -> list[SkinExample]:
    """The usable samples under `data` (the first `max_samples`) as `SkinExample`s, computed once and
    then read from `cache`."""
    if cache.exists():
        examples = torch.load(cache, weights_only=False)
        if examples[0].points.shape[1] != POINT_COLUMNS:
            raise InputError(f"{cache} was cached before points carried part features: delete it to recompute")
        return examples
    usable = (s for s in iter_samples(data) if s.points is not None and len(s.rig.skeleton) <= max_joints
              and not s.uuid.startswith(exclude))
    samples = list(itertools.islice(usable, max_samples))
    if not samples:
        raise InputError(f"no usable skinning samples under {data}")
    log.info("computing skinning priors for %d samples", len(samples))
    with ProcessPoolExecutor(workers) as pool:
        examples = list(pool.map(skin_example, samples, chunksize=8))
    torch.save(examples, cache)
    return examples


def augment(points: np.ndarray, joints: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Turn about the vertical (y), then shrink and shift inside the unit cube."""
    turn = Rotation.from_euler("y", rng.uniform(0, 2 * np.pi)).as_matrix()
    scale = rng.uniform(0.8, 1.0)
    shift = rng.uniform(-0.5, 0.5, size=3) * (1 - scale) * 0.5
    xyz = points[:, :3] @ turn.T * scale + shift
    return np.concatenate([xyz, points[:, 3:6] @ turn.T, points[:, 6:]], axis=1), joints @ turn.T * scale + shift


def padded(examples: list[SkinExample], rng: np.random.Generator, context: int, queries: int, augmented: bool):
    """Batch tensors, joints padded to the batch's largest skeleton: context points, their weights and
    prior, joints, parents' positions, the joint mask, query points and their weights and prior."""
    joint_count = max(len(e.joints) for e in examples)
    rows = []
    for example in examples:
        order = rng.permutation(len(example.points))[: context + queries]
        points, joints = example.points[order], example.joints
        if augmented:
            points, joints = augment(points, joints, rng)
        pad = joint_count - len(joints)
        weights = np.pad(example.weights[order].astype(np.float32), ((0, 0), (0, pad)))
        prior = np.pad(example.prior[order].astype(np.float32), ((0, 0), (0, pad)))
        parents = joints[np.maximum(example.parents, 0)]  # the root (parent -1) stands for its own parent
        rows.append((points, weights, prior, np.pad(joints, ((0, pad), (0, 0))), np.pad(parents, ((0, pad), (0, 0))),
                     np.arange(joint_count) < len(joints)))
    points, weights, prior, joints, parents, mask = (torch.tensor(np.stack(column)) for column in zip(*rows))

    def context_and_queries(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return t[:, :context], t[:, context:]

    return (*map(context_and_queries, (points.float(), weights, prior)), joints.float(), parents.float(), mask)


def make_batch(examples: list[SkinExample], schedule: DDPMSchedule, config: SkinningModelConfig, queries: int):
    """A function drawing noised training batches (inputs of `SkinningDenoiser.forward`, then the target)."""

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        rng = np.random.default_rng(int(torch.randint(2**62, (1,), generator=generator)))
        chosen = [examples[i] for i in rng.integers(0, len(examples), size=size)]
        (points, query_points), (weights, query_weights), (prior, query_prior), joints, parents, mask = padded(
            chosen, rng, config.points, queries, augmented=True)
        # Levels drawn with density falling as 1/sqrt(t): a third of batches at the lowest tenth, where
        # copying the noised function is the way to a low loss, so the denoiser learns to read it.
        t = (schedule.steps * torch.rand(size, generator=generator).square()).long()
        noise = torch.randn(weights.shape, generator=generator)
        noised = schedule.add_noise(2 * weights - 1, noise, t) * mask[:, None]
        target = (2 * query_weights - 1) * mask[:, None]
        return points, noised, prior, joints, parents, mask, t, query_points, query_prior, target

    return batch


def masked_mse(model: SkinningDenoiser, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """Mean squared error of the predicted clean weights over the slots in use."""
    *model_inputs, target = inputs
    mask = model_inputs[5]
    predicted = model(*model_inputs)
    return (predicted.float() - target).square().sum() / (mask.sum() * target.shape[1]).clamp(min=1)


# Noise levels at which validation reports the one-pass error: a denoiser whose error does not fall
# towards level 0 ignores the noised function it is given, and sampling it is only a regression.
PROBED_LEVELS = (999, 500, 100, 0)


def validation(examples: list[SkinExample], config: SkinningModelConfig, queries: int):
    """A function scoring a model on held-out examples, on the model's own schedule: L1 (summed over
    joints, as the paper) of its sampled weights and of the prior alone, at the examples' query
    points; and the mean squared error of one pass at each of `PROBED_LEVELS` (in [-1, 1] units)
    next to the prior's."""

    def validate(model: SkinningDenoiser) -> dict[str, float]:
        schedule, device = model.schedule, next(model.parameters()).device
        model_l1, prior_l1, errors = [], [], {level: [] for level in ("prior", *PROBED_LEVELS)}
        for index, example in enumerate(examples):
            rng = np.random.default_rng(index)
            (points, query_points), (weights, truth), (prior, query_prior), joints, parents, mask = padded(
                [example], rng, config.points, queries, augmented=False)
            generator = torch.Generator().manual_seed(index)
            predicted = sample_weights(model, schedule, points, prior, joints, parents, mask, query_points,
                                       query_prior, candidate_joints(query_prior[0], example.parents),
                                       generator=generator)
            model_l1.append(float((predicted - truth[0]).abs().sum(dim=1).mean()))
            prior_l1.append(float((query_prior[0] - truth[0]).abs().sum(dim=1).mean()))
            target = 2 * truth - 1
            errors["prior"].append(float((2 * query_prior - 1 - target).square().mean()))
            for level in PROBED_LEVELS:
                t = torch.tensor([level])
                noised = schedule.add_noise(2 * weights - 1, torch.randn(weights.shape, generator=generator), t)
                inputs = (points, noised, prior, joints, parents, mask, t, query_points, query_prior)
                with torch.no_grad():
                    clean = model(*(x.to(device) for x in inputs)).cpu()
                errors[level].append(float((clean - target).square().mean()))
        return {"l1": float(np.mean(model_l1)), "prior_l1": float(np.mean(prior_l1)),
                **{f"mse_{level}": float(np.mean(e)) for level, e in errors.items()}}

    return validate


def train_skinning(
    data: Path,
    out: Path,
    model_config: SkinningModelConfig,
    config: TrainConfig,
    device: str = "cpu",
    exclude: tuple[str, ...] = (),
    max_samples: int | None = None,
    queries: int = QUERIES,
    validation_percent: int = 8,
    validated: int = 48,
    workers: int = 2,
    init: Path | None = None,
) -> Path:
    """Train on every shard sample under `data` (but ids starting with an `exclude` prefix); returns
    the last checkpoint. Priors are computed once and cached in `out`. `init` starts from another
    checkpoint's weights (of the same config), with a fresh optimizer."""
    out.mkdir(parents=True, exist_ok=True)
    examples = load_examples(data, model_config.max_joints, exclude, max_samples, out / "examples.pt", workers)
    # Validation scores `validated` held-out rigs, distinct models before posed copies of them.
    held_out = sorted((e for e in examples if is_held_out(e.uuid, validation_percent)),
                      key=lambda e: "_pose" in e.uuid)[:validated]
    training = [e for e in examples if not is_held_out(e.uuid, validation_percent)]
    schedule = DDPMSchedule()
    torch.manual_seed(config.seed)
    return train(
        SkinningDenoiser(model_config, schedule),
        {"kind": "skinning", **model_config.to_dict(), "schedule": schedule.to_dict()},
        make_batch(training, schedule, model_config, queries),
        validation(held_out, model_config, queries),
        config,
        out,
        device,
        objective=masked_mse,
        init=init,
    )
