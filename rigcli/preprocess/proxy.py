"""A decimated stand-in for a mesh too large to rig whole, and the way its weights come back.

The skeleton and the weights follow the shape, which a million triangles describe little better than
fifty thousand, at many times the cost: a quadric-decimated proxy of `PROXY_FACES` triangles is
rigged instead, and each original vertex takes the weights of its closest point on the proxy's
surface, on a triangle of its own connected part.
"""

from __future__ import annotations

import fast_simplification
import numpy as np
import scipy.sparse
import scipy.spatial
import trimesh

from rigcli.preprocess import raycasting
from rigcli.preprocess.normalize import UnitCube
from rigcli.skinning.parts import connected_parts, weld

# Meshes with more faces than this are rigged on a proxy of this many: more than any mesh the models
# were trained and tuned on has, so those are rigged as they were.
PROXY_FACES = 50_000

# The decimator refuses collapses in flat regions, where a quadric has no unique minimum; a jitter
# far below any voxel the later stages use (in units of the mesh's longest side) gives it one.
JITTER = 1e-5

# Influences under this share of a vertex's strongest are dropped, as the skinning stages drop them.
FLOOR = 0.05


def decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A proxy of at most about `target_faces` triangles: vertices `(P,3)` in the input's frame, faces `(F,3)`.

    Vertices at the same place are welded first, so UV seams do not tear, and faces the weld
    collapses or repeats are dropped. Separate parts stay separate: an edge collapse never joins two.
    """
    cube = UnitCube.fit(vertices)
    welded, vertex_of = weld(vertices)
    corners = welded_faces(vertex_of[np.asarray(faces, np.int64)])
    if len(corners) <= target_faces:
        return cube.invert(welded), corners
    jitter = np.random.default_rng(0).normal(scale=JITTER, size=welded.shape)
    points, triangles = fast_simplification.simplify(
        welded + jitter, corners.astype(np.int32), target_count=target_faces
    )
    return cube.invert(points), np.asarray(triangles, np.int64)


def welded_faces(corners: np.ndarray) -> np.ndarray:
    """`corners` `(F,3)` without the faces that have a corner twice or that repeat an earlier face."""
    corners = corners[(corners != np.roll(corners, 1, axis=1)).all(axis=1)]
    return corners[np.sort(trimesh.grouping.unique_rows(np.sort(corners, axis=1))[0])]


def carry_weights(
    proxy_vertices: np.ndarray,
    proxy_faces: np.ndarray,
    proxy_weights: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
) -> np.ndarray:
    """`(V,J)` float32 weights for the mesh `vertices`, `faces`, from `proxy_weights` `(P,J)` on its proxy.

    Each vertex takes the barycentric blend of the proxy's weights at its closest point on the
    proxy, on a triangle that comes from the vertex's own connected part (from any part where the
    decimation left none), so a part never takes the weights of the part beside it. Influences under
    `FLOOR` of a vertex's strongest are dropped; rows sum to 1.
    """
    cube = UnitCube.fit(vertices)
    points, proxy_points = cube.apply(vertices), cube.apply(proxy_vertices)
    proxy_faces = np.asarray(proxy_faces, np.int64)
    part_of, triangle_part = matched_parts(points, faces, proxy_points, proxy_faces)
    triangle, barycentric = closest_triangles(points, part_of, proxy_points, proxy_faces, triangle_part)
    rows = np.repeat(np.arange(len(points)), 3)
    blend = scipy.sparse.csr_matrix(
        (barycentric.ravel(), (rows, proxy_faces[triangle].ravel())), shape=(len(points), len(proxy_points))
    )
    weights = np.asarray(blend @ np.asarray(proxy_weights, np.float64), np.float32)
    weights[weights < FLOOR * weights.max(axis=1, keepdims=True)] = 0.0
    return weights / weights.sum(axis=1, keepdims=True)


def matched_parts(
    points: np.ndarray, faces: np.ndarray, proxy_points: np.ndarray, proxy_faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The connected part of the mesh each of `points` lies on `(V,)`, and the one each proxy
    triangle comes from `(F,)`: the part most of its proxy part's vertices lie nearest to."""
    welded, vertex_of = weld(points)
    part_of = connected_parts(vertex_of[np.asarray(faces, np.int64)], len(welded))[vertex_of]
    proxy_parts = connected_parts(proxy_faces, len(proxy_points))
    nearest = part_of[scipy.spatial.cKDTree(points).query(proxy_points)[1]]
    votes = scipy.sparse.coo_matrix((np.ones(len(nearest)), (proxy_parts, nearest))).tocsr()
    return part_of, np.asarray(votes.argmax(axis=1)).ravel()[proxy_parts[proxy_faces[:, 0]]]


def closest_triangles(
    points: np.ndarray,
    part_of: np.ndarray,
    proxy_points: np.ndarray,
    proxy_faces: np.ndarray,
    triangle_part: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """For each of `points` `(V,3)` (in the unit cube), the proxy triangle with the closest point to
    it on its own part (`part_of` `(V,)`, `triangle_part` `(F,)`), or on any part where its own has
    none, and the barycentric coordinates `(V,3)` of that point."""
    triangle, barycentric = closest_points(points, proxy_points, proxy_faces)
    astray = np.flatnonzero((triangle_part[triangle] != part_of) & np.isin(part_of, triangle_part))
    # Only vertices near another part find it first: each part's are sought again on it alone.
    for part in np.unique(part_of[astray]):
        members, own = astray[part_of[astray] == part], np.flatnonzero(triangle_part == part)
        found, barycentric[members] = closest_points(points[members], proxy_points, proxy_faces[own])
        triangle[members] = own[found]
    return triangle, barycentric


def closest_points(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each of `points` `(V,3)`, the triangle of `vertices`, `faces` with the closest point to it
    `(V,)` and the barycentric coordinates `(V,3)` of that point."""
    closest = raycasting.scene(vertices, faces).compute_closest_points(raycasting.points(points))
    u, v = closest["primitive_uvs"].numpy().astype(np.float64).T
    barycentric = np.column_stack([1.0 - u - v, u, v]).clip(0.0, None)
    return closest["primitive_ids"].numpy().astype(np.int64), barycentric / barycentric.sum(axis=1, keepdims=True)
