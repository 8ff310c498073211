"""The noise schedule of the skinning diffusion: DDPM to train, deterministic DDIM to sample.

A schedule knows how to noise a clean sample and how to take one sampling step from a predicted
clean sample (x0-prediction, as the paper); it knows nothing of the network that makes the prediction.
"""

from __future__ import annotations

import torch


class DDPMSchedule:
    """`steps` noise levels with betas rising linearly from `beta_start` to `beta_end` (Ho et al. 2020)."""

    def __init__(self, steps: int = 1000, beta_start: float = 1e-4, beta_end: float = 0.02) -> None:
        self.steps, self.beta_start, self.beta_end = steps, beta_start, beta_end
        betas = torch.linspace(beta_start, beta_end, steps, dtype=torch.float64)
        self.alphas_cumprod = torch.cumprod(1 - betas, dim=0)

    def to_dict(self) -> dict:
        """What rebuilds this schedule: it is saved with the denoiser trained on it."""
        return {"steps": self.steps, "beta_start": self.beta_start, "beta_end": self.beta_end}

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(a_t) x0 + sqrt(1 - a_t) noise, for a batch of levels `t` `(B,)`."""
        a = self.alphas_cumprod.to(x0.device)[t].to(x0.dtype).view(-1, *([1] * (x0.dim() - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def timesteps(self, count: int = 25) -> list[int]:
        """`count` evenly spaced levels from the noisiest down to 0, for sampling."""
        return torch.linspace(self.steps - 1, 0, count).round().long().tolist()

    def step(self, x0: torch.Tensor, t: int, t_next: int | None, xt: torch.Tensor) -> torch.Tensor:
        """One deterministic DDIM step (eta 0) from level `t` to `t_next` (None: the clean sample)."""
        if t_next is None:
            return x0
        a, a_next = (float(self.alphas_cumprod[s]) for s in (t, t_next))
        noise = (xt - a**0.5 * x0) / (1 - a) ** 0.5
        return a_next**0.5 * x0 + (1 - a_next) ** 0.5 * noise
