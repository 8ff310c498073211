"""The bone heat refiner as a torch module, to train (train_refiner.py); `rig` runs its weights in
numpy (refine.py `Refiner`), which must give what this gives."""

from __future__ import annotations

import torch
import torch.nn as nn

from rigcli.skinning.refine import FEATURES, RefinerConfig


class RefinerNet(nn.Module):
    """Logit corrections `(B,K)` of the prior for the features `(B,K,FEATURES)` of each vertex's
    candidate bones; the inputs are standardized by the training set's `mean` and `std`."""

    def __init__(self, config: RefinerConfig) -> None:
        super().__init__()
        self.config = config
        inputs = config.candidates * FEATURES
        self.register_buffer("mean", torch.zeros(inputs))
        self.register_buffer("std", torch.ones(inputs))
        self.mlp = nn.Sequential(nn.Linear(inputs, config.width), nn.GELU(), nn.Linear(config.width, config.width),
                                 nn.GELU(), nn.Linear(config.width, config.candidates))
        # A zero correction is the prior: training starts from it.
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp((features.flatten(1) - self.mean) / self.std)
