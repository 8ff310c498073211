"""Which connected part of a mesh each vertex lies on, as numbers the skinning denoiser reads.

Artists weight a mesh made of many separate pieces (armour plates, a robot's shells, eyes and
buttons) piece by piece, often each to one bone, and a single welded body with smooth blends
across its joints. On data/train's artist rigs (`mt_*` aside), 88% of the one-part meshes carry 1.8
or more influences per vertex, against 21% of those with over 20 parts. Surface points alone do not
show where one part ends and the next begins; these features do.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import trimesh
from scipy.sparse.csgraph import connected_components

from rigcli.preprocess.normalize import UnitCube

PART_FEATURES = 2

# Part counts are read on a log scale, reaching 1 at this many parts.
MANY_PARTS = 1000


def weld(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices at the same place (to 1e-6 of the mesh's longest side) merged: the distinct positions
    in the mesh's unit cube, and `(V,)` the index of each vertex's among them. UV and normal seams
    split vertices that are one point of the surface."""
    welded, vertex_of = np.unique(np.round(UnitCube.fit(vertices).apply(vertices), 6), axis=0, return_inverse=True)
    return welded, vertex_of.ravel()


def part_features(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """`(V,PART_FEATURES)` float32: the share of the surface's area on the vertex's connected part
    (1 everywhere on a one-part mesh), and the mesh's count of parts on a log scale (0 for one part,
    1 for `MANY_PARTS` or more). Parts are connected through welded vertices."""
    welded, vertex_of = weld(vertices)
    corners = vertex_of[faces]
    edges = np.concatenate([corners[:, [0, 1]], corners[:, [1, 2]]])
    graph = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(welded),) * 2)
    count, part_of = connected_components(graph, directed=False)
    part_area = np.bincount(part_of[corners[:, 0]], trimesh.triangles.area(welded[corners]), minlength=count)
    share = part_area / max(part_area.sum(), 1e-12)
    many = min(np.log(count) / np.log(MANY_PARTS), 1.0)
    return np.stack([share[part_of[vertex_of]], np.full(len(vertices), many)], axis=1).astype(np.float32)
