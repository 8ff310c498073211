"""The skinning denoiser: a functional-diffusion network over weights as a function on the surface.

Following Functional Diffusion (Zhang et al. 2024) as MagicArticulate does: the noised function is
given as a set of surface points with their values; latent tokens read it one subset at a time
through cross-attention stages, each followed by self-attention among the latents, one token per
joint and global shape tokens, with the diffusion time entering every self-attention block through
adaptive LayerNorm. The clean function is then decoded at any query point, from the latents and
the noised values at the query's nearest context points, so a large mesh is evaluated in chunks of
its own vertices rather than resampled. Every point also carries the `part_features` of the mesh's
connected part it lies on: how artists paint a mesh depends on how many separate pieces it is made of.

Joint slots are handled symmetrically: a point's value vector enters as the sum of its weights times
each joint's embedding, and a (point, joint) output comes from that point's feature, that joint's
token and where the point lies relative to that joint and its bone, so the network cannot tie
meaning to a slot's index, and an unused slot (masked) is exactly inert. The output is the
residual to the bone heat prior, in the [-1, 1] range the diffusion runs in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn

from rigcli.layers import AdaptiveBlock, Block, ShapeEncoder, fourier_features, fourier_frequencies
from rigcli.models import ModelConfig
from rigcli.skinning.diffusion import DDPMSchedule
from rigcli.skinning.parts import PART_FEATURES


@dataclass
class SkinningModelConfig(ModelConfig):
    """The skinning denoiser's sizes."""

    latents: int = 64
    stages: int = 2  # subsets of the context points, read one per cross-attention stage
    blocks_per_stage: int = 2
    shape_tokens: int = 16
    fourier_frequencies: int = 8
    pair_width: int = 32  # of each (point, joint) feature the output head reads
    max_joints: int = 64
    points: int = 2048  # context points carrying the noised function, in training and at inference
    neighbours: int = 8  # context points whose noised values each query reads directly


class SkinningDenoiser(nn.Module):
    """Predicts clean weights (as the residual to the prior) from a noised function on the surface."""

    def __init__(self, config: SkinningModelConfig, schedule: DDPMSchedule | None = None) -> None:
        super().__init__()
        self.config = config
        # The noise levels the time input counts: sampling must walk the schedule it was trained on.
        self.schedule = schedule or DDPMSchedule()
        width = config.width
        self.register_buffer("frequencies", fourier_frequencies(config.fourier_frequencies))
        point_features = 3 + 3 + 6 * config.fourier_frequencies
        self.shape = ShapeEncoder(width, config.heads, config.shape_tokens, 1, config.fourier_frequencies)
        self.joint_embedding = nn.Sequential(nn.Linear(2 * point_features - 6, width), nn.GELU(), nn.Linear(width, width))
        self.time_embedding = nn.Sequential(nn.Linear(width, width), nn.GELU(), nn.Linear(width, width))
        self.point_embedding = nn.Linear(point_features, width)
        # Zero at first, so a model trained before these features existed starts as it was.
        self.part_embedding = nn.Linear(PART_FEATURES, width, bias=False)
        nn.init.zeros_(self.part_embedding.weight)
        self.value_embedding = nn.Linear(width, width, bias=False)  # a joint's embedding, per unit of f_t
        self.prior_embedding = nn.Linear(width, width, bias=False)  # a joint's embedding, per unit of prior
        self.latents = nn.Parameter(torch.randn(config.latents, width) * 0.02)
        self.reads = nn.ModuleList(Block(width, config.heads, cross=True) for _ in range(config.stages))
        self.blocks = nn.ModuleList(
            AdaptiveBlock(width, config.heads) for _ in range(config.stages * config.blocks_per_stage)
        )
        self.query_read = Block(width, config.heads, cross=True)
        self.point_pair = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, config.pair_width))
        self.joint_pair = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, config.pair_width))
        # Read per (point, joint): the pair feature, the prior, the local f_t and the `PAIR_GEOMETRY` numbers.
        self.head = nn.Sequential(nn.Linear(config.pair_width + 2 + PAIR_GEOMETRY, 64), nn.GELU(),
                                  nn.Linear(64, 64), nn.GELU(), nn.Linear(64, 1))
        # A zero residual to start with: an untrained model gives the prior, and learns corrections to it.
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def forward(
        self,
        points: torch.Tensor,
        noised: torch.Tensor,
        prior: torch.Tensor,
        joints: torch.Tensor,
        parents: torch.Tensor,
        mask: torch.Tensor,
        t: torch.Tensor,
        queries: torch.Tensor,
        query_prior: torch.Tensor,
    ) -> torch.Tensor:
        """The clean function `(B,M,J)` in [-1, 1] at `queries`; see `encode` and `decode`."""
        tokens = self.encode(points, self.shape(points), noised, prior, joints, parents, mask, t)
        return self.decode(tokens, queries, query_prior, mask)

    def encode(self, points, shape, noised, prior, joints, parents, mask, t) -> tuple[torch.Tensor, ...]:
        """Latent and joint tokens from the noised function; with the joints, parents, context points
        and f_t there, everything `decode` reads.

        `points` `(B,N,POINT_COLUMNS)` surface points with normals and part features, `shape` their
        `self.shape(points)` tokens (the same at every diffusion level, so a sampler computes them
        once), `noised` `(B,N,J)` f_t there, `prior` `(B,N,J)` the bone heat prior in [0, 1],
        `joints` and `parents` `(B,J,3)` each joint's position and its parent's (the root's own),
        `mask` `(B,J)` the slots in use, `t` `(B,)` the diffusion level.
        """
        valid = mask.to(points.dtype)[..., None]
        joint_tokens = self.joint_embedding(torch.cat([self.embed_xyz(joints), self.embed_xyz(parents)], -1)) * valid
        time = self.time_embedding(timestep_features(t, self.config.width))
        # A point's values enter as a blend of joint embeddings: f_t and the prior both in [0, 1] units.
        context = (
            self.embed_points(points)
            + torch.einsum("bnj,bjw->bnw", (noised + 1) / 2, self.value_embedding(joint_tokens))
            + torch.einsum("bnj,bjw->bnw", prior, self.prior_embedding(joint_tokens))
        )
        latents = self.latents.expand(len(points), -1, -1)
        keys = torch.cat([torch.ones_like(mask[:, :1]).expand(-1, latents.shape[1] + shape.shape[1]), mask], dim=1)
        per_stage = self.config.blocks_per_stage
        for stage, (read, subset) in enumerate(zip(self.reads, context.chunk(self.config.stages, dim=1))):
            latents = read(latents, context=subset)
            sequence = torch.cat([latents, shape, joint_tokens], dim=1)
            for block in self.blocks[stage * per_stage : (stage + 1) * per_stage]:
                sequence = block(sequence, time, keys)
            latents, joint_tokens = sequence[:, : latents.shape[1]], sequence[:, -joint_tokens.shape[1] :]
        return latents, joint_tokens, joints, parents, points[..., :3], noised

    def decode(self, tokens: tuple[torch.Tensor, ...], queries: torch.Tensor, query_prior: torch.Tensor,
               mask: torch.Tensor, nearest: torch.Tensor | None = None) -> torch.Tensor:
        """The clean function `(B,M,J)` at `queries` `(B,M,POINT_COLUMNS)` whose prior is
        `query_prior` `(B,M,J)`; `nearest` is `nearest_points` of the queries among the context
        points, when already known."""
        latents, joint_tokens, joints, parents, context_points, noised = tokens
        if nearest is None:
            nearest = nearest_points(queries[..., :3], context_points, self.config.neighbours)
        valid = mask[:, None].to(queries.dtype)
        batch = torch.arange(len(noised), device=noised.device)[:, None, None]
        local = noised[batch, nearest].mean(dim=2) * valid  # f_t averaged over each query's neighbours
        feature = (
            self.embed_points(queries)
            + torch.einsum("bmj,bjw->bmw", query_prior, self.prior_embedding(joint_tokens))
            + torch.einsum("bmj,bjw->bmw", (local + 1) / 2 * valid, self.value_embedding(joint_tokens))
        )
        feature = self.query_read(feature, context=torch.cat([latents, joint_tokens], dim=1),
                                  mask=torch.cat([torch.ones_like(mask[:, :1]).expand(-1, latents.shape[1]), mask], 1))
        pair = self.point_pair(feature)[:, :, None] * self.joint_pair(joint_tokens)[:, None]
        geometry = pair_geometry(queries[..., :3], joints, parents)
        residual = self.head(torch.cat([pair, query_prior[..., None], local[..., None], geometry], dim=-1))[..., 0]
        return (2 * query_prior - 1 + residual) * valid

    def embed_xyz(self, xyz: torch.Tensor) -> torch.Tensor:
        return torch.cat([xyz, fourier_features(xyz, self.frequencies)], dim=-1)

    def embed_points(self, points: torch.Tensor) -> torch.Tensor:
        """`(B,N,width)` features of points with normals and part features (the point embeddings' sum)."""
        xyz = points[..., :3]
        geometry = torch.cat([xyz, points[..., 3:6], fourier_features(xyz, self.frequencies)], -1)
        return self.point_embedding(geometry) + self.part_embedding(points[..., 6:])


PAIR_GEOMETRY = 6

# A point's columns: position, normal, then `part_features` of the vertex it lies nearest.
POINT_COLUMNS = 6 + PART_FEATURES


def nearest_points(queries: torch.Tensor, points: torch.Tensor, count: int) -> torch.Tensor:
    """`(B,M,count)` indices of the `count` points `(B,N,3)` nearest each query `(B,M,3)`, a query's
    own point left out: whose f_t `decode` averages for that query.

    Through the latents alone the denoiser never learned to read f_t (its error was the same for
    clean and pure-noise input); read there, f_t is one step from the output at low noise, and the
    mean over neighbours shrinks the noise a query sees by sqrt(count) without copying its own.
    """
    distances = torch.cdist(queries, points)
    distances = distances.masked_fill(distances < 1e-6, math.inf)
    return distances.topk(count, dim=-1, largest=False).indices


def pair_geometry(points: torch.Tensor, joints: torch.Tensor, parents: torch.Tensor) -> torch.Tensor:
    """`(B,M,J,PAIR_GEOMETRY)`: each point's offset from each joint, its distance to it, and its
    distance to the bone from that joint to its parent with how far along the bone it projects.

    Artists' weights change across a joint's bones and fall off with distance from them; handing the
    head these numbers spares it from recovering sharp boundaries out of a low-rank product of tokens.
    """
    offset = points[:, :, None] - joints[:, None]  # (B,M,J,3)
    bone = (parents - joints)[:, None]  # (B,1,J,3); zero for the root, whose parent is itself
    along = ((offset * bone).sum(-1) / bone.square().sum(-1).clamp(min=1e-8)).clamp(0, 1)
    to_bone = (offset - along[..., None] * bone).norm(dim=-1)
    return torch.cat([offset, offset.norm(dim=-1, keepdim=True), to_bone[..., None], along[..., None]], dim=-1)


def timestep_features(t: torch.Tensor, width: int) -> torch.Tensor:
    """Sinusoidal features `(B,width)` of integer diffusion levels, as the Transformer's positions."""
    half = width // 2
    frequencies = torch.exp(-math.log(10_000) * torch.arange(half, device=t.device) / half)
    angles = t.float()[:, None] * frequencies
    return torch.cat([angles.sin(), angles.cos()], dim=-1)
