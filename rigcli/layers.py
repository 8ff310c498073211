"""Transformer pieces both models are built from: attention, a pre-LayerNorm block, Fourier features."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


def fourier_features(xyz: torch.Tensor, frequencies: torch.Tensor) -> torch.Tensor:
    """`(...,3)` points -> `(...,6F)`: sines, then cosines, of each coordinate at each frequency."""
    angles = (xyz[..., None] * frequencies).flatten(-2)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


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
        cache: dict | None = None,
    ) -> torch.Tensor:
        batch, length, width = x.shape
        query = self.split_heads(self.query(x))
        key, value = (self.split_heads(t) for t in self.key_value(x if context is None else context).chunk(2, dim=-1))
        if cache is not None:
            if "key" in cache:
                key = torch.cat([cache["key"], key], dim=2)
                value = torch.cat([cache["value"], value], dim=2)
            cache["key"], cache["value"] = key, value
        # With a cache, a single new query may see every cached key, so causality is implied.
        is_causal = causal and query.shape[2] > 1
        mixed = F.scaled_dot_product_attention(query, key, value, is_causal=is_causal)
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
                cache: dict | None = None) -> torch.Tensor:
        context = self.norm_context(context) if self.norm_context is not None else None
        x = x + self.attention(self.norm_attention(x), context, causal, cache)
        return x + self.mlp(self.norm_mlp(x))
