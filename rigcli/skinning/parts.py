"""Vertices that are one point of the surface: seams in the UVs split them, the weights must not."""

from __future__ import annotations

import numpy as np

from rigcli.preprocess.normalize import UnitCube


def weld(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices at the same place (to 1e-6 of the mesh's longest side) merged: the distinct positions
    in the mesh's unit cube, and `(V,)` the index of each vertex's among them. UV and normal seams
    split vertices that are one point of the surface."""
    welded, vertex_of = np.unique(np.round(UnitCube.fit(vertices).apply(vertices), 6), axis=0, return_inverse=True)
    return welded, vertex_of.ravel()
