"""The up scorer: a PointNet that rates how upright a point cloud looks.

A mesh's up axis is the one of the six whose turn to Y up it rates highest (orient.py's views), so
the model only has to know what upright looks like, and every axis is judged the same way.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rigcli.models import read_checkpoint
from rigcli.preprocess.orient import TWISTS, UP_AXES, candidate_views, surface_sample


@dataclass
class UpScorerConfig:
    width: int = 64
    threshold: float = 0.5  # below this confidence the file's own convention (Y up) is kept


class UpScorer(nn.Module):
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


def load_up_scorer(path: str | os.PathLike) -> UpScorer:
    weights, config = read_checkpoint(path, "up")
    model = UpScorer(UpScorerConfig(**config))
    model.load_state_dict(weights)
    return model.eval()


def model_config(config: UpScorerConfig) -> dict:
    return {"kind": "up", **asdict(config)}


@torch.no_grad()
def up_probabilities(model: UpScorer, cloud: np.ndarray) -> np.ndarray:
    """`(6,)`: how likely each of `UP_AXES` is to be the up axis of the points with normals `cloud`."""
    device = next(model.parameters()).device
    views = torch.from_numpy(candidate_views(cloud, TWISTS)).to(device)
    return torch.softmax(model.scores(views).mean(dim=-1), dim=-1).cpu().numpy()


def detect_up(model: UpScorer, vertices: np.ndarray, faces: np.ndarray, seed: int = 0) -> tuple[str, float]:
    """The likeliest up axis of a mesh among `UP_AXES`, and the scorer's confidence in it."""
    probabilities = up_probabilities(model, surface_sample(vertices, faces, seed=seed))
    best = int(probabilities.argmax())
    return UP_AXES[best], float(probabilities[best])
