"""The paper's frame: mesh and skeleton scaled and translated together into the cube [-0.5, 0.5]^3."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigcli.errors import InputError
from rigcli.rig import Skeleton


@dataclass(frozen=True)
class UnitCube:
    """`apply` maps the input frame to the unit cube as `(p - center) * scale`; `invert` maps back."""

    center: np.ndarray
    scale: float

    @classmethod
    def fit(cls, vertices: np.ndarray) -> UnitCube:
        """Bounding-box centre to the origin and the largest extent to 1."""
        vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
        if len(vertices) == 0 or not np.isfinite(vertices).all():
            raise InputError("the mesh has no vertices or has NaN/infinite coordinates")
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        extent = float((high - low).max())
        if extent <= 0:
            raise InputError("the mesh is a single point: it has no extent to normalize")
        return cls((low + high) / 2, 1.0 / extent)

    def apply(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, np.float64) - self.center) * self.scale

    def invert(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, np.float64) / self.scale + self.center

    def apply_skeleton(self, skeleton: Skeleton) -> Skeleton:
        return skeleton.transformed(self.scale, -self.center * self.scale)
