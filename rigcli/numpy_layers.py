"""The shipped models' layers in numpy: `rig` runs their forward passes over the weights of a
checkpoint (rigcli.models.read_arrays) without importing torch, which takes longer than a rig.
Each matches its torch counterpart (rigcli.layers, torch.nn) to float32 precision."""

from __future__ import annotations

import numpy as np
import scipy.special

Weights = dict[str, np.ndarray]


def linear(weights: Weights, name: str, x: np.ndarray) -> np.ndarray:
    """`nn.Linear` `name` of the state dict `weights`, applied to `x` `(..., in)`."""
    return x.astype(np.float32) @ weights[f"{name}.weight"].T + weights[f"{name}.bias"]


def layer_norm(weights: Weights, name: str, x: np.ndarray) -> np.ndarray:
    """`nn.LayerNorm` `name` over the last axis."""
    centred = x - x.mean(axis=-1, keepdims=True)
    normed = centred / np.sqrt((centred**2).mean(axis=-1, keepdims=True) + 1e-5)
    return normed * weights[f"{name}.weight"] + weights[f"{name}.bias"]


def gelu(x: np.ndarray) -> np.ndarray:
    """GELU, exactly as torch's default (by the error function)."""
    return 0.5 * x * (1 + scipy.special.erf(x / np.sqrt(2))).astype(x.dtype)


def softmax(x: np.ndarray) -> np.ndarray:
    """The softmax over the last axis (a -inf entry gets 0)."""
    shares = np.exp(x - x.max(axis=-1, keepdims=True))
    return shares / shares.sum(axis=-1, keepdims=True)


def block(weights: Weights, name: str, x: np.ndarray, heads: int, length: int | None = None) -> np.ndarray:
    """`rigcli.layers.Block` `name` on one sequence `(L, width)`, or on sequences of `length` laid
    end to end, each attending to itself alone: self-attention, then the MLP, each a residual after
    its LayerNorm."""
    normed = layer_norm(weights, f"{name}.norm_attention", x)
    query = linear(weights, f"{name}.attention.query", normed)
    key, value = np.split(linear(weights, f"{name}.attention.key_value", normed), 2, axis=-1)
    query, key, value = (t.reshape(-1, length or len(x), heads, t.shape[-1] // heads).transpose(0, 2, 1, 3)
                         for t in (query, key, value))
    scores = query @ key.transpose(0, 1, 3, 2) / np.sqrt(query.shape[-1])
    mixed = softmax(scores) @ value
    x = x + linear(weights, f"{name}.attention.out", mixed.transpose(0, 2, 1, 3).reshape(len(x), -1))
    return x + linear(weights, f"{name}.mlp.2", gelu(linear(weights, f"{name}.mlp.0", layer_norm(weights, f"{name}.norm_mlp", x))))
