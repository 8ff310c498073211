"""The up scorer: a PointNet that rates how upright a point cloud looks.

A mesh's up axis is the one of the six whose turn to Y up it rates highest (orient.py's views), so
the model only has to know what upright looks like, and every axis is judged the same way.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass

import numpy as np

from rigcli.models import read_arrays
from rigcli.numpy_layers import Weights, gelu, linear, softmax
from rigcli.preprocess.orient import TWISTS, UP_AXES, candidate_views, surface_sample


@dataclass
class UpScorerConfig:
    width: int = 64
    threshold: float = 0.5  # below this confidence the file's own up is kept; set at export, on held-out rigs


class UpScorer:
    """The trained scorer as `rig` runs it: `UpScorerNet`'s forward pass (up_scorer_net.py) in numpy
    over its weights, so that `--up auto` never imports torch."""

    def __init__(self, config: UpScorerConfig, weights: Weights) -> None:
        self.config, self.weights = config, weights

    def scores(self, views: np.ndarray) -> np.ndarray:
        """Uprightness logits `(...)` of views `(..., N, 6)`."""
        w = self.weights
        points = linear(w, "points.4", gelu(linear(w, "points.2", gelu(linear(w, "points.0", views)))))
        return linear(w, "head.2", gelu(linear(w, "head.0", points.max(axis=-2))))[..., 0]


def load_up_scorer(path: str | os.PathLike) -> UpScorer:
    weights, config = read_arrays(path, "up")
    return UpScorer(UpScorerConfig(**config), weights)


def model_config(config: UpScorerConfig) -> dict:
    return {"kind": "up", **asdict(config)}


def up_probabilities(model: UpScorer, cloud: np.ndarray) -> np.ndarray:
    """`(6,)`: how likely each of `UP_AXES` is to be the up axis of the points with normals `cloud`."""
    scores = model.scores(candidate_views(cloud, TWISTS)).mean(axis=-1).astype(np.float64)
    return softmax(scores)


def detect_up(model: UpScorer, vertices: np.ndarray, faces: np.ndarray, seed: int = 0) -> tuple[str, float]:
    """The likeliest up axis of a mesh among `UP_AXES`, and the scorer's confidence in it."""
    probabilities = up_probabilities(model, surface_sample(vertices, faces, seed=seed))
    best = int(probabilities.argmax())
    return UP_AXES[best], float(probabilities[best])
