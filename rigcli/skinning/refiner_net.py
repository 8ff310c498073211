"""The bone heat refiner as a torch module, to train (train_refiner.py); `rig` runs its weights in
numpy (refine.py `Refiner`), which must give what this gives."""

from __future__ import annotations

import torch
import torch.nn as nn

from rigcli.skinning.refine import CONTEXT, FEATURES, RefinerConfig


class Correction(nn.Module):
    """Logit corrections `(B,K)` for the features `(B,K,F)` of each vertex's candidate bones, each
    candidate's from its own features by one small MLP; the features are standardized by the
    training set's `mean` and `std`."""

    def __init__(self, features: int, width: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(features))
        self.register_buffer("std", torch.ones(features))
        self.mlp = nn.Sequential(nn.Linear(features, width), nn.GELU(), nn.Linear(width, 1))
        # A zero correction keeps the weights it corrects: training starts from them.
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp((features - self.mean) / self.std).squeeze(-1)


class RefinerNet(nn.Module):
    """The first pass's corrections of the prior (`candidate_features`), and the second's of the first
    pass's weights (those features and `context_features`)."""

    def __init__(self, config: RefinerConfig) -> None:
        super().__init__()
        self.config = config
        self.first = Correction(FEATURES, config.width)
        self.second = Correction(FEATURES + CONTEXT, config.width)

    def forward(self, features: torch.Tensor, second: bool = False) -> torch.Tensor:
        return (self.second if second else self.first)(features)
