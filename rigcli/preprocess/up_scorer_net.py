"""The up scorer as a torch module, to train (train_up_scorer.py); `rig --up auto` runs its weights in
numpy (up_scorer.py `UpScorer`), which must give what this gives."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rigcli.preprocess.orient import TWISTS, candidate_views
from rigcli.preprocess.up_scorer import UpScorerConfig


class UpScorerNet(nn.Module):
    """PointNet: a shared MLP per point, the maximum over points, and an MLP to one uprightness logit."""

    def __init__(self, config: UpScorerConfig) -> None:
        super().__init__()
        self.config = config
        width = config.width
        self.points = nn.Sequential(nn.Linear(6, width // 2), nn.GELU(), nn.Linear(width // 2, width), nn.GELU(),
                                    nn.Linear(width, 2 * width))
        self.head = nn.Sequential(nn.Linear(2 * width, width), nn.GELU(), nn.Linear(width, 1))

    def scores(self, views: torch.Tensor) -> torch.Tensor:
        """Uprightness logits `(...)` of views `(..., N, 6)`."""
        return self.head(self.points(views).amax(dim=-2)).squeeze(-1)

    def forward(self, views: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of the candidate views `(B, 6, N, 6)` against the index of the upright one `(B,)`."""
        return F.cross_entropy(self.scores(views), up)


@torch.no_grad()
def net_probabilities(model: UpScorerNet, cloud: np.ndarray) -> np.ndarray:
    """`up_scorer.up_probabilities` of the torch module, on its device."""
    device = next(model.parameters()).device
    views = torch.from_numpy(candidate_views(cloud, TWISTS)).to(device)
    return torch.softmax(model.scores(views).mean(dim=-1), dim=-1).cpu().numpy()
