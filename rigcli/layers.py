"""Transformer pieces both models are built from: attention, a pre-LayerNorm block, Fourier features."""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F


def fourier_frequencies(count: int) -> torch.Tensor:
    """Octaves pi * 2^k: the coarsest spans the unit cube, each next one resolves twice as finely."""
    return math.pi * 2.0 ** torch.arange(count)


def fourier_features(xyz: torch.Tensor, frequencies: torch.Tensor) -> torch.Tensor:
    """`(...,3)` points -> `(...,6F)`: sines, then cosines, of each coordinate at each frequency."""
    angles = (xyz[..., None] * frequencies).flatten(-2)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class KVCache:
    """One attention layer's keys and values of the positions decoded so far, in buffers allocated
    once for `capacity` positions: growing them by concatenation copied the whole cache every step,
    a quarter of the time of a 100-bone generation."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.length = 0
        self.key: torch.Tensor | None = None
        self.value: torch.Tensor | None = None

    def extend(self, key: torch.Tensor, value: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Append `(B,heads,L,D)` keys and values; return every position's so far."""
        if self.key is None:
            shape = (*key.shape[:2], self.capacity, key.shape[3])
            self.key, self.value = key.new_empty(shape), value.new_empty(shape)
        end = self.length + key.shape[2]
        if end > self.capacity:
            raise ValueError(f"the cache holds {self.capacity} positions, not {end}")
        self.key[:, :, self.length : end] = key
        self.value[:, :, self.length : end] = value
        self.length = end
        return self.key[:, :, :end], self.value[:, :, :end]

    def keep(self, rows: torch.Tensor) -> None:
        """Keep only the batch rows `rows` (ascending indices), moved to the front of the same
        buffers; only the positions filled so far are copied."""
        for buffer in (self.key, self.value):
            buffer[: len(rows), :, : self.length] = buffer[rows, :, : self.length]
        self.key, self.value = self.key[: len(rows)], self.value[: len(rows)]


class Attention(nn.Module):
    """Multi-head attention; `cache` holds this layer's past keys and values during generation."""

    def __init__(self, width: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.query = nn.Linear(width, width)
        self.key_value = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor | None = None,
        causal: bool = False,
        cache: KVCache | None = None,
        mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """`mask` `(B,keys)`: False marks keys no query may attend to (unused joint slots)."""
        batch, length, width = x.shape
        query = self.split_heads(self.query(x))
        key, value = (self.split_heads(t) for t in self.key_value(x if context is None else context).chunk(2, dim=-1))
        if cache is not None:
            key, value = cache.extend(key, value)
        # With a cache, a single new query may see every cached key, so causality is implied.
        is_causal = causal and query.shape[2] > 1
        mask = None if mask is None else mask[:, None, None, :]
        mixed = F.scaled_dot_product_attention(query, key, value, attn_mask=mask, is_causal=is_causal)
        return self.out(mixed.transpose(1, 2).reshape(batch, length, width))

    def split_heads(self, t: torch.Tensor) -> torch.Tensor:
        """`(B,L,W)` -> `(B,heads,L,W/heads)`."""
        return t.view(t.shape[0], t.shape[1], self.heads, -1).transpose(1, 2)


class Block(nn.Module):
    """Pre-LayerNorm transformer block: attention then a 4x GELU MLP, each with a residual."""

    def __init__(self, width: int, heads: int, cross: bool = False) -> None:
        super().__init__()
        self.norm_attention = nn.LayerNorm(width)
        self.norm_context = nn.LayerNorm(width) if cross else None
        self.attention = Attention(width, heads)
        self.norm_mlp = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width))

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None, causal: bool = False,
                cache: KVCache | None = None, mask: torch.Tensor | None = None) -> torch.Tensor:
        context = self.norm_context(context) if self.norm_context is not None else None
        x = x + self.attention(self.norm_attention(x), context, causal, cache, mask)
        return x + self.mlp(self.norm_mlp(x))


class AdaptiveBlock(nn.Module):
    """A self-attention block whose LayerNorms are shifted, scaled and gated by a conditioning vector
    (the diffusion time), as DiT's adaLN-Zero: zero-initialized, so each block starts as identity."""

    def __init__(self, width: int, heads: int) -> None:
        super().__init__()
        self.norm_attention = nn.LayerNorm(width, elementwise_affine=False)
        self.attention = Attention(width, heads)
        self.norm_mlp = nn.LayerNorm(width, elementwise_affine=False)
        self.mlp = nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width))
        self.modulation = nn.Linear(width, 6 * width)
        nn.init.zeros_(self.modulation.weight)
        nn.init.zeros_(self.modulation.bias)

    def forward(self, x: torch.Tensor, condition: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """`x` `(B,L,W)`, `condition` `(B,W)`, `mask` `(B,L)` as in `Attention`."""
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = self.modulation(condition)[:, None].chunk(6, dim=-1)
        x = x + gate_a * self.attention(self.norm_attention(x) * (1 + scale_a) + shift_a, mask=mask)
        return x + gate_m * self.mlp(self.norm_mlp(x) * (1 + scale_m) + shift_m)


@torch.no_grad()
def farthest_points(xyz: torch.Tensor, count: int) -> torch.Tensor:
    """Indices `(B,count)` of a farthest-point sample of each `(B,N,3)` cloud, from its first point."""
    batch = len(xyz)
    rows = torch.arange(batch, device=xyz.device)
    chosen = torch.zeros(batch, count, dtype=torch.long, device=xyz.device)
    distance = torch.full(xyz.shape[:2], math.inf, device=xyz.device)
    for i in range(1, count):
        newest = xyz[rows, chosen[:, i - 1]]
        distance = torch.minimum(distance, ((xyz - newest[:, None]) ** 2).sum(dim=-1))
        chosen[:, i] = distance.argmax(dim=1)
    return chosen


class ShapeEncoder(nn.Module):
    """`(B,N,6)` points with normals in the unit cube -> `(B,S,width)` shape tokens.

    With `point_queries` each learned query also carries the embedding of one of S farthest-point
    samples of the cloud (3DShape2VecSet's point queries), so every shape token is anchored at a
    place on the surface that a decoder can match against coordinates. That projection starts at
    zero: an encoder fine-tuned into point queries starts out computing what it did before.
    """

    def __init__(self, width: int, heads: int, tokens: int, layers: int, frequencies: int,
                 point_queries: bool = False) -> None:
        super().__init__()
        self.anchor = None
        if point_queries:
            self.anchor = nn.Linear(width, width)
            nn.init.zeros_(self.anchor.weight)
            nn.init.zeros_(self.anchor.bias)
        self.register_buffer("frequencies", fourier_frequencies(frequencies))
        self.embed = nn.Linear(3 + 3 + 6 * frequencies, width)
        self.queries = nn.Parameter(torch.randn(tokens, width) * 0.02)
        self.read = Block(width, heads, cross=True)
        self.refine = nn.ModuleList(Block(width, heads) for _ in range(layers))
        self.norm = nn.LayerNorm(width)

    def forward(self, points: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        """`extra` `(B,E,width)`: more queries read alongside the learned ones; their `E` tokens come last."""
        xyz, normals = points[..., :3], points[..., 3:6]
        features = self.embed(torch.cat([xyz, normals, fourier_features(xyz, self.frequencies)], dim=-1))
        queries = self.queries.expand(len(points), -1, -1)
        if self.anchor is not None:
            anchors = farthest_points(xyz, len(self.queries))
            queries = queries + self.anchor(features[torch.arange(len(points), device=points.device)[:, None], anchors])
        if extra is not None:
            queries = torch.cat([queries, extra], dim=1)
        latents = self.read(queries, context=features)
        for block in self.refine:
            latents = block(latents)
        return self.norm(latents)
