"""A mesh's pieces: the vertices that are one point of the surface (seams in the UVs split them, the
weights must not), and the connected parts the faces make of them."""

from __future__ import annotations

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components

from rigcli.preprocess.normalize import UnitCube


def weld(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices at the same place (to 1e-6 of the mesh's longest side) merged: the distinct positions
    in the mesh's unit cube, and `(V,)` the index of each vertex's among them. UV and normal seams
    split vertices that are one point of the surface."""
    welded, vertex_of = np.unique(np.round(UnitCube.fit(vertices).apply(vertices), 6), axis=0, return_inverse=True)
    return welded, vertex_of.ravel()


def connected_parts(faces: np.ndarray, count: int) -> np.ndarray:
    """`(count,)` the connected part of each of `count` vertices, vertices joined by the faces' edges."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    return connected_components(graph, directed=False)[1]
