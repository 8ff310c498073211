"""Transformer pieces the learned models are built from: attention, a pre-LayerNorm block, Fourier features."""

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


class Attention(nn.Module):
    """Multi-head self-attention."""

    def __init__(self, width: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.query = nn.Linear(width, width)
        self.key_value = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """`mask` `(B,keys)`: False marks keys no query may attend to (padding)."""
        batch, length, width = x.shape
        query = self.split_heads(self.query(x))
        key, value = (self.split_heads(t) for t in self.key_value(x).chunk(2, dim=-1))
        mask = None if mask is None else mask[:, None, None, :]
        mixed = F.scaled_dot_product_attention(query, key, value, attn_mask=mask)
        return self.out(mixed.transpose(1, 2).reshape(batch, length, width))

    def split_heads(self, t: torch.Tensor) -> torch.Tensor:
        """`(B,L,W)` -> `(B,heads,L,W/heads)`."""
        return t.view(t.shape[0], t.shape[1], self.heads, -1).transpose(1, 2)


class Block(nn.Module):
    """Pre-LayerNorm transformer block: attention then a 4x GELU MLP, each with a residual."""

    def __init__(self, width: int, heads: int) -> None:
        super().__init__()
        self.norm_attention = nn.LayerNorm(width)
        self.attention = Attention(width, heads)
        self.norm_mlp = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width))

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.attention(self.norm_attention(x), mask)
        return x + self.mlp(self.norm_mlp(x))
