"""The bone heat refiner as a torch module, to train (train_refiner.py); `rig` runs its weights in
numpy (refine.py `Refiner`), which must give what this gives."""

from __future__ import annotations

import torch
import torch.nn as nn

from rigcli.skinning.refine import FEATURES, RefinerConfig


class RefinerNet(nn.Module):
    """Logit corrections `(B,K)` of the prior for the features `(B,K,FEATURES)` of each vertex's
    candidate bones, each candidate's from its own features by one small MLP; the features are
    standardized by the training set's `mean` and `std`."""

    def __init__(self, config: RefinerConfig) -> None:
        super().__init__()
        self.config = config
        self.register_buffer("mean", torch.zeros(FEATURES))
        self.register_buffer("std", torch.ones(FEATURES))
        self.mlp = nn.Sequential(nn.Linear(FEATURES, config.width), nn.GELU(), nn.Linear(config.width, 1))
        # A zero correction is the prior: training starts from it.
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp((features - self.mean) / self.std).squeeze(-1)
