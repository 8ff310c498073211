"""Volumetric geodesic distances from vertices to bones, and the skinning prior built on them.

After Geodesic Voxel Binding (Dionne and de Lasa 2013): voxelize the solid and walk the 26-neighbour
voxel graph outwards from every bone. Walking inside the solid is what keeps a finger from being
pulled by the finger next to it. Each vertex is bound to its nearest bone that way, and the bindings
are blended over the surface by a heat equilibrium, as in bone heat (Baran and Popovic 2007).
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage
import scipy.sparse
import scipy.sparse.linalg
import scipy.spatial
from scipy.sparse.csgraph import dijkstra

from rigcli.geometry import bridges, point_segment_distances, points_along, symmetric, voxel_graph, voxel_index
from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.remesh import solid_voxels
from rigcli.rig import Skeleton
from rigcli.skinning.parts import weld

# Voxels a path through the grid may overshoot: each end snaps to a voxel centre.
SLACK = 2.0

# How far a leaf joint's bone reaches past it, as a fraction of its parent's bone.
LEAF_EXTENSION = 0.5

# Measured best on the 199 artist rigs of data/train (precision, recall, L1 and deformation against
# artists' weights; see weights/README.md). `HEAT` is how firmly a vertex holds to its nearest bone
# against the blending over the surface, per unit of (vertex area / squared distance to that bone):
# bone heat's 1 blends wider than artists paint.
RESOLUTION = 64
HEAT = 3.0
THRESHOLD = 0.05
# Bones whose distances differ by less than this (in the unit cube) share a vertex's binding.
TIE = 1e-3
# No vertex is nearer its bone than this in the heat equation, which divides by the distance squared.
NEAREST = 1e-3


def volumetric_geodesic_distances(
    vertices: np.ndarray,
    faces: np.ndarray,
    skeleton: Skeleton,
    resolution: int = RESOLUTION,
    margin: float = np.inf,
    solid: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> np.ndarray:
    """`(V,J)` float32 shortest paths through the solid from each vertex to the bone each joint owns.

    Joint j owns the segments from it to its children; a leaf's bone carries on past it. Distances are
    in units of the longest side of the mesh's bounding box, so they do not depend on the model's
    scale; `resolution` voxels span that side. Parts that float free of the body (eyes, accessories)
    are bridged to their nearest neighbour, so every distance is finite, except that distances more
    than `margin` beyond a vertex's nearest bone are left infinite: no falloff needs them, and not
    following them keeps large solids fast. `solid` is the `solid_voxels` at `resolution` of the
    mesh moved into its unit cube (`UnitCube.fit(vertices)`), where they are made already.
    """
    cube = UnitCube.fit(vertices)
    vertices, joints = cube.apply(vertices), cube.apply(skeleton.joints)

    occupancy, origin, pitch = solid_voxels(vertices, faces, resolution) if solid is None else solid
    cells = np.argwhere(occupancy)
    centres = origin + pitch * cells
    index = voxel_index(cells, occupancy.shape)
    one_way = voxel_graph(cells, index, pitch)
    graph = one_way + one_way.T + bridges(occupancy, cells, index, pitch)
    segments = owned_segments(joints, skeleton.parents)
    graph = source_edges(graph, bone_samples(*segments, pitch / 2), centres)

    offset, voxel = scipy.spatial.cKDTree(centres).query(vertices)  # each vertex's nearest voxel
    sources = len(cells) + np.arange(len(joints))
    # No joint more than `margin` beyond a vertex's nearest (after the slack comes off) is further.
    nearest_bone = dijkstra(graph, indices=sources, min_only=True)[voxel] + offset
    limit = nearest_bone.max() + margin + SLACK * pitch
    distances = np.empty((len(vertices), len(joints)), np.float32)
    for joint, source in enumerate(sources):
        distances[:, joint] = dijkstra(graph, indices=source, limit=limit)[voxel] + offset
    # Both ends of a path are off by up to a voxel, so take the slack off, but never go below the
    # straight line: where nothing is in the way that is the exact answer.
    distances = np.maximum(distances - SLACK * pitch, segment_distances(vertices, *segments))
    distances[distances > distances.min(axis=1, keepdims=True) + margin] = np.inf
    return distances.astype(np.float32)


def geodesic_prior(
    vertices: np.ndarray,
    faces: np.ndarray,
    skeleton: Skeleton,
    resolution: int = RESOLUTION,
    heat: float = HEAT,
    threshold: float = THRESHOLD,
    solid: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> np.ndarray:
    """`(V,J)` float32 skinning weights from volumetric geodesic distances; see `weights_from_distances`.
    `solid` is as `volumetric_geodesic_distances` takes it."""
    # Only the nearest bones bind a vertex: paths further than a tie beyond it are not followed.
    distances = volumetric_geodesic_distances(vertices, faces, skeleton, resolution, margin=TIE, solid=solid)
    return weights_from_distances(vertices, faces, distances, heat, threshold)


def weights_from_distances(
    vertices: np.ndarray,
    faces: np.ndarray,
    distances: np.ndarray,
    heat: float = HEAT,
    threshold: float = THRESHOLD,
) -> np.ndarray:
    """`(V,J)` float32 weights: each vertex bound to its nearest joint by `distances` `(V,J)` (in
    units of the mesh's longest side; ties shared), blended over the surface by the heat equilibrium
    `(L + H) w = H p`, rows summing to 1.

    `L` is the cotangent Laplacian, `p` the bindings, and `H` each vertex's area times `heat` over its
    squared distance: a vertex near its bone keeps its binding, one far from every bone (the middle of
    a thick body, the skin around a joint) takes the blend of its neighbours'. Vertices at the same
    place are welded first, so seams in the UVs are not seams in the weights. Influences below
    `threshold` of a vertex's strongest are dropped, because artists' weights are sparse.
    """
    welded, vertex_of = weld(vertices)
    nearest = np.full((len(welded), distances.shape[1]), np.inf)
    np.minimum.at(nearest, vertex_of, distances)
    closest = nearest.min(axis=1, keepdims=True)
    bindings = (nearest <= closest + TIE).astype(np.float64)
    shared = bindings.sum(axis=1, keepdims=True)
    laplacian, areas = cotangent_laplacian(welded, vertex_of[faces])
    hold = heat * shared[:, 0] * areas / np.maximum(closest[:, 0], NEAREST) ** 2
    # A vertex in no triangle has no area: it keeps its binding alone.
    hold = np.where(areas > 0, hold, 1.0)
    system = (laplacian + scipy.sparse.diags(hold)).tocsc()
    # The system is strictly diagonally dominant, so it factorizes without pivoting, in an ordering
    # for symmetric matrices (a third of the time of the default on 100k vertices).
    factors = scipy.sparse.linalg.splu(system, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0,
                                       options={"SymmetricMode": True})
    weights = np.clip(factors.solve(hold[:, None] * bindings / shared), 0, None)
    weights[weights < threshold * weights.max(axis=1, keepdims=True)] = 0.0
    return (weights / weights.sum(axis=1, keepdims=True))[vertex_of].astype(np.float32)


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> tuple[scipy.sparse.csr_matrix, np.ndarray]:
    """The `(V,V)` cotangent Laplacian (half the cotangents of the angles opposite each edge, negative
    ones taken as 0 so the heat equation keeps its weights in [0, 1]) and each vertex's third of the
    area of its triangles."""
    corners = vertices[faces]
    twice_area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    rows, cols, cotangents = [], [], []
    for corner in range(3):
        at, left, right = faces[:, corner], faces[:, (corner + 1) % 3], faces[:, (corner + 2) % 3]
        u, v = vertices[left] - vertices[at], vertices[right] - vertices[at]
        # A triangle without area (welded corners, collinear ones) joins nothing.
        cotangent = np.where(twice_area > 1e-12, (u * v).sum(axis=1) / np.maximum(twice_area, 1e-12), 0.0)
        rows.append(left)
        cols.append(right)
        cotangents.append(np.maximum(cotangent, 0) / 2)
    edges = symmetric(np.concatenate(rows), np.concatenate(cols), np.concatenate(cotangents), len(vertices))
    laplacian = scipy.sparse.diags(np.asarray(edges.sum(axis=1)).ravel()) - edges
    return laplacian.tocsr(), np.bincount(faces.ravel(), np.repeat(twice_area / 6, 3), minlength=len(vertices))


def owned_segments(joints: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bones as segments: heads `(S,3)`, tails `(S,3)` and the joint that owns each `(S,)`.

    A joint owns the segments to its children. A leaf's bone carries on past it in its parent's
    direction: a bare point would lose every vertex to the parent's bone, which ends at that same point.
    (A lone root is a leaf without a parent: its bone is its point.)
    """
    child = np.flatnonzero(parents >= 0)
    leaf = np.setdiff1d(np.arange(len(joints)), parents)
    beyond = joints[leaf] + LEAF_EXTENSION * (joints[leaf] - joints[np.maximum(parents[leaf], 0)])
    owner = np.concatenate([parents[child], leaf])
    return joints[owner], np.concatenate([joints[child], beyond]), owner


def bone_samples(
    heads: np.ndarray, tails: np.ndarray, owner: np.ndarray, spacing: float
) -> list[np.ndarray]:
    """Per joint, points no further than `spacing` apart along the segments it owns (every joint owns one)."""
    points = [[] for _ in range(owner.max() + 1)]
    for head, tail, joint in zip(heads, tails, owner):
        points[joint].append(points_along(head, tail, spacing))
    return [np.concatenate(p) for p in points]


def segment_distances(
    points: np.ndarray, heads: np.ndarray, tails: np.ndarray, owner: np.ndarray
) -> np.ndarray:
    """`(P,J)` straight-line distance from each point to the nearest segment each joint owns."""
    segments = np.stack([heads, tails], axis=1)
    return np.stack([point_segment_distances(points, segments[owner == joint]) for joint in range(owner.max() + 1)], axis=1)


def source_edges(
    graph: scipy.sparse.csr_matrix, samples: list[np.ndarray], centres: np.ndarray
) -> scipy.sparse.csr_matrix:
    """The graph with a source node per joint appended, with one-way edges into the voxels its bone touches.

    Each bone sample enters the solid at its nearest voxel, at the cost of its distance to it, so a
    bone that leaves the solid (or a joint in empty space) still counts but never comes out closer
    than it is in straight-line distance. Edges run one way so no path can shortcut through a bone.
    """
    count, tree = len(centres), scipy.spatial.cKDTree(centres)
    rows, cols, lengths = [], [], []
    for joint, points in enumerate(samples):
        length, voxel = tree.query(points)
        order = np.lexsort((length, voxel))  # per voxel, its closest sample first
        voxel, first = np.unique(voxel[order], return_index=True)
        rows.append(np.full(len(voxel), joint))
        cols.append(voxel)
        lengths.append(np.maximum(length[order][first], 1e-9))  # never zero, so the edge is stored
    size = count + len(samples)
    sources = scipy.sparse.csr_matrix(
        (np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))), shape=(len(samples), size)
    )
    graph = scipy.sparse.csr_matrix((graph.data, graph.indices, graph.indptr), shape=(count, size))
    return scipy.sparse.vstack([graph, sources]).tocsr()

