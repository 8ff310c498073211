"""The skinning prior: bone heat (Baran and Popovic 2007), as Blender's Automatic Weights does it.

Each vertex is bound to its nearest bone, if it can see that bone: the straight segment from the
vertex to the bone enters the surface through no triangle's front, as Blender casts it, or, on a
mesh of many parts, stays inside the solid; so a leg is not bound to the other leg's bone however
close they stand. The bindings are blended over the surface by the heat equilibrium
`(L + H) w = H p`; a vertex that sees no bone holds to nothing and takes its neighbours' blend.
The Laplacian is `robust_laplacian`'s, which stays well behaved on the non-manifold, many-part
meshes artists make.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import robust_laplacian
import scipy.sparse
import scipy.sparse.linalg

from rigcli.preprocess import raycasting
from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.remesh import solid_voxels
from rigcli.rig import Skeleton
from rigcli.skinning.parts import connected_parts, weld

# Voxels across the longest side of the solid the visibility test walks through.
RESOLUTION = 64
# How firmly a vertex holds to its bone against the blending over the surface, per unit of (vertex
# area / squared distance to the bone); chosen on data/train's artist rigs (weights/README.md).
HEAT = 4.0
# Influences below this share of a vertex's strongest are dropped: artists' weights are sparse.
THRESHOLD = 0.05
# How far a leaf joint's bone reaches past it, as a fraction of its distance to its parent.
LEAF_EXTENSION = 0.5
# Bones whose (relative) distances differ by less than this share a vertex's binding.
TIE = 1e-4
# No vertex is nearer its bone than this (in the unit cube) in the heat, which divides by its square.
NEAREST = 1e-3

Solid = tuple[np.ndarray, np.ndarray, float]


def skinning_prior(
    vertices: np.ndarray,
    faces: np.ndarray,
    skeleton: Skeleton,
    solid: Solid | None = None,
    threshold: float = THRESHOLD,
) -> np.ndarray:
    """`(V,J)` float32 skinning weights by bone heat, rows summing to 1, every vertex weighted.

    `solid` is `solid_voxels(vertices, faces, RESOLUTION)` where the caller has it already. Vertices
    at the same place are welded first, so seams in the UVs are not seams in the weights. A part where
    no vertex sees a bone (an eye, a buckle off the skeleton) is bound to its nearest bones regardless.
    """
    surface, _, _, weights = bone_heat(vertices, faces, skeleton, solid)
    return sparse_rows(weights, threshold)[surface.vertex_of].astype(np.float32)


def bone_heat(vertices: np.ndarray, faces: np.ndarray, skeleton: Skeleton,
              solid: Solid | None = None) -> tuple[Surface, np.ndarray, np.ndarray, np.ndarray]:
    """The mesh `welded_surface`, its skeleton's bones (heads and tails `(J,3)` in the surface's unit
    cube) and their `heat_weights` `(V',J)` over the welded vertices, not yet floored."""
    surface = welded_surface(vertices, faces)
    heads, tails = bones(surface.cube.apply(skeleton.joints), skeleton.parents)
    return surface, heads, tails, heat_weights(surface, heads, tails, solid)


@dataclass
class Surface:
    """A mesh welded for skinning: its distinct positions in its unit cube, the index among them of
    each input vertex, its triangles over them (degenerate ones dropped), their normals and parts."""

    cube: UnitCube
    vertices: np.ndarray
    vertex_of: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    parts: np.ndarray
    mesh: tuple[np.ndarray, np.ndarray]  # the input vertices and faces, which the solid is made of


def welded_surface(vertices: np.ndarray, faces: np.ndarray) -> Surface:
    welded, vertex_of = weld(vertices)
    corners = vertex_of[faces]
    corners = corners[(corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2]) & (corners[:, 2] != corners[:, 0])]
    return Surface(UnitCube.fit(vertices), welded, vertex_of, corners, vertex_normals(welded, corners),
                   connected_parts(corners, len(welded)), (vertices, faces))


def heat_weights(surface: Surface, heads: np.ndarray, tails: np.ndarray,
                 solid: Solid | None = None) -> np.ndarray:
    """`(V,J)` the heat equilibrium of the welded `surface` with the bones `heads`..`tails` in its unit
    cube, clipped at 0 and not yet floored: every bone keeps a trace of weight nearly everywhere."""
    welded, corners, cube = surface.vertices, surface.faces, surface.cube
    distances = facing_distances(welded, surface.normals, heads, tails)
    closest = distances.min(axis=1)
    nearest = distances <= closest[:, None] * (1 + TIE)
    vertex, bone = np.nonzero(nearest)
    starts, ends = welded[vertex], nearest_on_bones(welded[vertex], heads[bone], tails[bone])
    # A mesh of one part is one skin, which the rays see exactly, where the solid, a voxel thicker
    # than the surface, joins what lies close (a finger to the one beside it). Many parts overlap
    # in shells that hide bones from the rays: there the solid sees past them, the rays past the
    # bones that poke out of it, and each finds bones the other misses.
    seen = np.zeros(len(vertex), bool)
    if surface.parts.max(initial=0) > 0:
        occupancy, origin, pitch = solid_voxels(*surface.mesh, RESOLUTION) if solid is None else solid
        seen = inside(starts, ends, occupancy, cube.apply(origin), pitch * cube.scale)
    if not seen.all():
        seen[~seen] = unentered(starts[~seen], ends[~seen], welded, corners)
    sources = np.zeros_like(nearest)
    sources[vertex[seen], bone[seen]] = True

    laplacian, mass = robust_laplacian.mesh_laplacian(welded, corners)
    mass = mass.diagonal()
    # A vertex in no triangle, or on a part where no vertex sees a bone, holds to its nearest bones.
    part = surface.parts
    blind = (mass <= 0) | (np.bincount(part, sources.any(axis=1)) == 0)[part]
    sources[blind] = nearest[blind]
    shared = sources.sum(axis=1)
    hold = np.where(mass > 0, HEAT * shared * mass / np.maximum(closest, NEAREST) ** 2, 1.0)
    hold[shared == 0] = 0.0
    system = (laplacian + scipy.sparse.diags(hold)).tocsc()
    # The system is symmetric and positive definite, so it factorizes without pivoting, in an
    # ordering for symmetric matrices.
    factors = scipy.sparse.linalg.splu(system, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0,
                                       options={"SymmetricMode": True})
    return np.clip(factors.solve(hold[:, None] * sources / np.maximum(shared, 1)[:, None]), 0, None)


def sparse_rows(weights: np.ndarray, threshold: float = THRESHOLD) -> np.ndarray:
    """`weights` `(V,J)` less the influences below `threshold` of each row's strongest, rows summing to 1."""
    weights = weights.copy()
    weights[weights < threshold * weights.max(axis=1, keepdims=True)] = 0.0
    return weights / weights.sum(axis=1, keepdims=True)


def bones(joints: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heads and tails `(J,3)` of each joint's bone: from the joint to the mean of its children, as in
    Blender; a leaf's carries on past it away from its parent (a lone root's is its point)."""
    children = np.bincount(parents[parents >= 0], minlength=len(joints))
    summed = np.zeros_like(joints)
    np.add.at(summed, parents[parents >= 0], joints[parents >= 0])
    leaf = joints + LEAF_EXTENSION * (joints - joints[np.maximum(parents, 0)])
    tails = np.where(children[:, None] > 0, summed / np.maximum(children, 1)[:, None], leaf)
    return joints, tails


def facing_distances(points: np.ndarray, normals: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """`(P,J)` distance from each point to each bone, divided by how much the point's normal faces
    away from the bone (from 1 facing straight away to 1/2000 facing it), as Blender does: a surface
    that turns its back on a bone is not that bone's."""
    distances = np.empty((len(points), len(heads)))
    for joint, (head, tail) in enumerate(zip(heads, tails)):
        away = points - nearest_on_bones(points, head[None], tail[None])
        length = np.linalg.norm(away, axis=1)
        cosine = (away * normals).sum(axis=1) / np.maximum(length, 1e-12)
        distances[:, joint] = length / (0.5 * (cosine + 1.001))
    return distances


def nearest_on_bones(points: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """`(P,3)` the nearest point to each point on its bone (heads and tails `(P,3)`, or `(1,3)` for all)."""
    direction = tails - heads
    along = ((points - heads) * direction).sum(axis=1) / np.maximum((direction**2).sum(axis=1), 1e-300)
    return heads + along.clip(0.0, 1.0)[:, None] * direction


def inside(starts: np.ndarray, ends: np.ndarray, occupancy: np.ndarray, origin: np.ndarray, pitch: float) -> np.ndarray:
    """`(P,)` whether each segment from `starts` to `ends` `(P,3)` stays in the occupied voxels,
    sampled half a voxel apart; the solid reaches a voxel past the surface, so a segment starting
    at a vertex starts inside."""
    steps = int(np.ceil(np.linalg.norm(ends - starts, axis=1).max(initial=0) / (pitch / 2))) + 1
    shape = np.array(occupancy.shape)
    clear = np.ones(len(starts), bool)
    for t in np.linspace(0.0, 1.0, steps + 1):
        cells = np.rint((starts + t * (ends - starts) - origin) / pitch).astype(np.int64)
        within = ((cells >= 0) & (cells < shape)).all(axis=1)
        cells = np.clip(cells, 0, shape - 1)
        clear &= within & occupancy[cells[:, 0], cells[:, 1], cells[:, 2]]
    return clear


def unentered(starts: np.ndarray, ends: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """`(P,)` whether each segment from `starts` to `ends` `(P,3)` crosses no triangle of the mesh from
    its front, as Blender's bone heat tests visibility: leaving the mesh through a back is no obstacle."""
    scene = raycasting.scene(vertices, faces)
    corners = vertices[faces]
    fronts = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(ends - starts, axis=1)
    direction = (ends - starts) / np.maximum(length, 1e-12)[:, None]
    # Blender's margins: the segment's first and last 1e-5 are skipped, so that the vertex's own
    # triangles and a bone lying on the surface do not hide it.
    origin, left = starts + 1e-5 * (ends - starts), length * (1 - 2e-5)
    clear = np.ones(len(starts), bool)
    going = np.flatnonzero(left > 0)
    while len(going):
        hits = scene.cast_rays(raycasting.points(np.concatenate([origin[going], direction[going]], axis=1)))
        t, triangle = hits["t_hit"].numpy(), hits["primitive_ids"].numpy()
        short = t < left[going]
        front = short & ((fronts[np.where(short, triangle, 0)] * direction[going]).sum(axis=1) < 0)
        clear[going[front]] = False
        # Past a back, the ray goes on from just beyond it.
        going, step = going[short & ~front], t[short & ~front] + 1e-6
        origin[going] += step[:, None] * direction[going]
        left[going] -= step
    return clear


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """`(V,3)` unit normals, the mean of the unit normals of the faces around each vertex (0 for none),
    as Blender's bone heat has them: a sliver of a triangle turns a vertex as much as a large one."""
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    summed = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(summed, faces[:, corner], normals)
    return summed / np.maximum(np.linalg.norm(summed, axis=1, keepdims=True), 1e-30)
