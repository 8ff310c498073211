"""Skinning weights for a mesh and its skeleton from the trained denoiser, on top of the bone heat prior."""

from __future__ import annotations

import logging
import os

import numpy as np
import scipy.spatial
import torch
import trimesh

from rigcli.models import read_checkpoint
from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.sample import prepare_points
from rigcli.rig import Mesh, Skeleton
from rigcli.skinning.diffusion import DDPMSchedule
from rigcli.skinning.model import SkinningDenoiser, SkinningModelConfig, nearest_points
from rigcli.skinning.parts import part_features

log = logging.getLogger("rigcli")

QUERY_CHUNK = 8192  # vertices decoded at once: bounds memory on 200k-vertex meshes

# Influences under this share of a vertex's strongest are dropped, and so are joints outside
# `candidate_joints`: the model's small errors around "no influence" would otherwise add up over
# dozens of joints.
INFLUENCE_FLOOR = 0.05

# Sampled functions averaged per mesh, and the power their mean is raised to before rows are
# normalized. One DDIM sample carries its draw's noise into every vertex; the mean of a few
# estimates the expected weights instead, but blurs their boundaries, which the power sharpens again.
# Chosen on the 19 held-out artist models of data/train as the setting whose worst gain over the
# prior is largest, across L1 and deformation and across the smoothly painted models (1.8 or more
# influences per vertex) and the rest: the sharpest setting suits the second group and not the first.
SAMPLES = 4
SHARPNESS = 1.5

# The share of the model's weights in the result on a one-part mesh, the rest the prior's. Artists
# paint most one-part meshes smoothly (see parts.py), close to the prior, which the model alone
# does not beat there and half of each does (weights/README.md); multi-part meshes take the
# model's weights whole.
ONE_PART_TRUST = 0.5


def candidate_joints(prior: torch.Tensor, parents: np.ndarray) -> torch.Tensor:
    """`(M,J)` bool: the joints the prior `(M,J)` weights at each point, with their parents and
    children (`parents` covers the first joints; later, padded, slots get none).

    The prior's own joints miss much of the artists' weight, because the prior puts the boundary
    between a bone and the next at the joint, where artists of different sources put it earlier or
    later. So the model may move weight one joint up or down the chain, where nearly all the
    artists' weight lies, but no further.
    """
    adjacent = torch.eye(prior.shape[-1], device=prior.device)
    child = np.flatnonzero(parents >= 0)
    adjacent[child, parents[child]] = adjacent[parents[child], child] = 1
    return (prior > 0).float() @ adjacent > 0


def load_denoiser(path: str | os.PathLike) -> SkinningDenoiser:
    """The denoiser from a checkpoint (its config inside; optimizer state ignored)."""
    weights, config = read_checkpoint(path, "skinning")
    # Files written before schedules were saved with their model were trained on the default one.
    schedule = DDPMSchedule(**config.pop("schedule", {}))
    model = SkinningDenoiser(SkinningModelConfig(**config), schedule)
    model.load_state_dict(weights)
    return model.eval()


@torch.no_grad()
def sample_weights(
    model: SkinningDenoiser,
    schedule: DDPMSchedule,
    points: torch.Tensor,
    prior: torch.Tensor,
    joints: torch.Tensor,
    parents: torch.Tensor,
    mask: torch.Tensor,
    queries: torch.Tensor,
    query_prior: torch.Tensor,
    support: torch.Tensor,
    steps: int = 25,
    samples: int = SAMPLES,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """`(M,J)` weights at one shape's `queries` (batch of one): the mean of `samples` clean functions,
    each by DDIM from noise on the context `points` and decoded at the queries a chunk at a time;
    raised to `SHARPNESS`, kept among each query's `support` `(M,J)` (see `candidate_joints`) and
    above `INFLUENCE_FLOOR` of the strongest (a row left empty falls back to the prior),
    non-negative, rows summing to 1; on the CPU, wherever the model is. The noise is drawn on the
    CPU, so a seed gives the same draw on every device."""
    device = next(model.parameters()).device
    points, prior, joints, parents, mask, queries, query_prior, support = (
        t.to(device) for t in (points, prior, joints, parents, mask, queries, query_prior, support))
    shape = model.shape(points)
    # Each step decodes at the context points themselves: their neighbours are found once.
    nearest = nearest_points(points[..., :3], points[..., :3], model.config.neighbours)
    levels = schedule.timesteps(steps)
    mean = 0
    for _ in range(samples):
        x = torch.randn(prior.shape, generator=generator).to(device) * mask[:, None]
        for level, next_level in zip(levels, [*levels[1:], None]):
            tokens = model.encode(points, shape, x, prior, joints, parents, mask, torch.tensor([level], device=device))
            if next_level is not None:
                x = schedule.step(model.decode(tokens, points, prior, mask, nearest), level, next_level, x) * mask[:, None]
        clean = torch.cat([model.decode(tokens, q, p, mask)[0] for q, p in
                           zip(queries.split(QUERY_CHUNK, dim=1), query_prior.split(QUERY_CHUNK, dim=1))])
        mean = mean + ((clean + 1) / 2).clamp(0, 1) / samples
    weights = mean**SHARPNESS * support
    weights[weights < INFLUENCE_FLOOR * weights.max(dim=1, keepdim=True).values] = 0
    empty = weights.sum(dim=1) < 1e-6
    weights[empty] = query_prior[0][empty]
    return (weights / weights.sum(dim=1, keepdim=True)).cpu()


def diffusion_weights(
    mesh: Mesh, skeleton: Skeleton, prior: np.ndarray, model: SkinningDenoiser, seed: int = 0,
    points: tuple[np.ndarray, UnitCube] | None = None,
) -> np.ndarray:
    """`(V,J)` weights for the mesh's vertices given its skeleton and bone heat prior `(V,J)`; on a
    one-part mesh, blended with the prior (see `ONE_PART_TRUST`). `points` is the mesh's
    `prepare_points` with `POINT_COUNT` points and `seed`, where it is made already.

    A skeleton with more joints than the model has slots keeps the prior.
    """
    if len(skeleton) > model.config.max_joints:
        log.warning("the skeleton has %d joints, more than the skinning model's %d: using the bone heat prior",
                    len(skeleton), model.config.max_joints)
        return prior
    points, cube = prepare_points(mesh.vertices, mesh.faces, seed=seed) if points is None else points
    points = points[np.random.default_rng(seed).choice(len(points), model.config.points, replace=False)]
    vertices = cube.apply(mesh.vertices)
    parts = part_features(mesh.vertices, mesh.faces)
    queries = np.hstack([vertices, trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).vertex_normals, parts])
    nearest = scipy.spatial.cKDTree(vertices).query(points[:, :3])[1]
    points = np.hstack([points, parts[nearest]])
    joints = cube.apply(skeleton.joints)
    parents = joints[np.maximum(skeleton.parents, 0)]  # the root stands for its own parent
    mask = torch.ones(1, len(skeleton), dtype=torch.bool)
    query_prior = batch_of_one(prior)
    weights = sample_weights(model, model.schedule, *map(batch_of_one, (points, prior[nearest], joints, parents)),
                             mask, batch_of_one(queries), query_prior, candidate_joints(query_prior[0], skeleton.parents),
                             generator=torch.Generator().manual_seed(seed)).numpy()
    one_part = parts[0, 1] == 0
    return ONE_PART_TRUST * weights + (1 - ONE_PART_TRUST) * prior if one_part else weights


def batch_of_one(array: np.ndarray) -> torch.Tensor:
    return torch.tensor(array, dtype=torch.float32)[None]
