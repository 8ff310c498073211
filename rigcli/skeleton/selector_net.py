"""The joint selector as a torch module, to train (train_selector.py); `rig` runs its weights in
numpy (select.py `Selector`), which must give what this gives."""

from __future__ import annotations

import os

import numpy as np
import torch
import torch.nn as nn

from rigcli.layers import Block, fourier_features, fourier_frequencies
from rigcli.models import read_checkpoint
from rigcli.skeleton.select import FEATURES, SelectorConfig


class JointSelector(nn.Module):
    """Logits `(B,J)` that each joint of a curve skeleton is one an artist keeps, and the moves
    `(B,J,3)` that take it to where the artist's joint is."""

    def __init__(self, config: SelectorConfig) -> None:
        super().__init__()
        self.config = config
        self.register_buffer("frequencies", fourier_frequencies(config.frequencies), persistent=False)
        self.embed = nn.Linear(3 + 6 * config.frequencies + FEATURES, config.width)
        # PointNet-style: each patch point embedded alone, the patch summed up by the maximum.
        self.patch = nn.Sequential(nn.Linear(6, config.width // 2), nn.GELU(),
                                   nn.Linear(config.width // 2, config.width))
        self.blocks = nn.ModuleList(Block(config.width, config.heads) for _ in range(config.layers))
        self.head = nn.Sequential(nn.LayerNorm(config.width), nn.Linear(config.width, 4))

    def forward(self, positions: torch.Tensor, patches: torch.Tensor, features: torch.Tensor,
                mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`positions` `(B,J,3)` about the cloud's centroid, `patches` `(B,J,6*PATCH)` around each
        joint (`joint_patches`), `features` `(B,J,FEATURES)`, `mask` `(B,J)` False for padding."""
        reach = self.config.reach
        patches = patches.unflatten(-1, (-1, 6))
        patches = torch.cat([patches[..., :3] / reach, patches[..., 3:]], dim=-1)
        x = self.embed(torch.cat([positions, fourier_features(positions, self.frequencies), features], dim=-1))
        x = x + self.patch(patches).amax(dim=2)
        for block in self.blocks:
            x = block(x, mask=mask)
        out = self.head(x)
        return out[..., 0], reach * torch.tanh(out[..., 1:])


def pad(arrays: list[list[np.ndarray]]) -> tuple[torch.Tensor, ...]:
    """`(*arrays (B,J,C), mask (B,J))`: each list of per-curve arrays `(J,C)` (positions about the
    cloud's centroid, `joint_patches`, `joint_features`, ...) padded to the longest curve."""
    sizes = [len(array) for array in arrays[0]]
    batches = [torch.zeros(len(sizes), max(sizes), rows[0].shape[1]) for rows in arrays]
    mask = torch.zeros(len(sizes), max(sizes), dtype=torch.bool)
    for row, size in enumerate(sizes):
        for batch, rows in zip(batches, arrays):
            batch[row, :size] = torch.as_tensor(rows[row], dtype=torch.float32)
        mask[row, :size] = True
    return *batches, mask


@torch.no_grad()
def predict(model: JointSelector, positions: np.ndarray, patches: np.ndarray,
            features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`(J,)` how likely the model thinks each joint of one curve is to be kept, and `(J,3)` how it
    would move each, from the joints' positions about the cloud's centroid, patches and features."""
    device = next(model.parameters()).device
    logits, moves = model(*(t.to(device) for t in pad([[positions], [patches], [features]])))
    return torch.sigmoid(logits)[0].cpu().numpy(), moves[0].double().cpu().numpy()


def load_joint_selector(path: str | os.PathLike) -> JointSelector:
    """The selector of a checkpoint as a torch module (config inside; optimizer state ignored)."""
    weights, config = read_checkpoint(path, "selector")
    model = JointSelector(SelectorConfig(**config))
    model.load_state_dict(weights)
    return model.eval()
