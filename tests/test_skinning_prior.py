"""The bone heat skinning prior: every vertex weighted, bones bind only what sees them."""

from __future__ import annotations

import numpy as np
import trimesh

from conftest import RIGGED, requires_shared
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.remesh import solid_voxels
from rigcli.rig import Skeleton
from rigcli.skinning.heat import RESOLUTION, skinning_prior


def box(low: list[float], high: list[float]) -> trimesh.Trimesh:
    low, high = np.array(low), np.array(high)
    return trimesh.creation.box(high - low, trimesh.transformations.translation_matrix((low + high) / 2))


def two_fingers() -> tuple[np.ndarray, np.ndarray, Skeleton]:
    """A palm with a thick finger and a thin one, 0.2 apart, each with a bone along its middle.

    Much of the thick finger is nearer in space to the thin finger's bone than to its own.
    """
    palm = box([-1.2, 0, 0], [0.4, 0.4, 0.4])
    thick = box([-1.2, 0.4, 0], [-0.1, 3, 0.4])
    thin = box([0.1, 0.4, 0.15], [0.3, 3, 0.35])
    mesh = trimesh.util.concatenate([palm, thick, thin])
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=0.1)
    joints = [[-0.4, 0.2, 0.2], [-0.65, 0.6, 0.2], [-0.65, 2.8, 0.2], [0.2, 0.6, 0.25], [0.2, 2.8, 0.25]]
    names = ["palm", "thick", "thick_tip", "thin", "thin_tip"]
    skeleton = Skeleton(np.array(joints), np.array([-1, 0, 1, 0, 3]), names)
    return vertices, faces, skeleton


def with_ring(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh and a ring beside `two_fingers`' palm, apart from the hand: a part of its own."""
    ring = box([0.5, 0.0, 0.0], [0.7, 0.2, 0.4])
    return np.concatenate([vertices, ring.vertices]), np.concatenate([faces, ring.faces + len(vertices)])


def test_a_finger_is_not_bound_to_the_bone_of_the_finger_beside_it() -> None:
    vertices, faces, skeleton = two_fingers()
    thick = (vertices[:, 0] < -0.1 + 1e-9) & (vertices[:, 1] > 0.5)
    weights = skinning_prior(vertices, faces, skeleton)
    assert (weights[thick][:, 3:] == 0).all()
    # With a ring beside the palm the hand has many parts, where the solid decides what a vertex
    # sees: seeing through everything (a solid that fills the grid), the thin finger's bones reach across.
    vertices, faces = with_ring(vertices, faces)
    thick = np.concatenate([thick, np.zeros(len(vertices) - len(thick), bool)])
    assert (skinning_prior(vertices, faces, skeleton)[thick][:, 3:] == 0).all()
    occupancy, origin, pitch = solid_voxels(vertices, faces, RESOLUTION)
    blind = skinning_prior(vertices, faces, skeleton, (np.ones_like(occupancy), origin, pitch))
    assert (blind[thick][:, 3:].sum(axis=1) > 0).sum() > 500


def one_piece_hand(gap: float) -> tuple[np.ndarray, np.ndarray, Skeleton]:
    """`two_fingers`' hand as one closed surface, its fingers `gap` apart, each with a bone along its
    middle: the thick finger's prism of cells joined to the thin one's through the palm."""
    xs, ys, zs = [-1.2, 0.1 - gap, 0.1, 0.3], [0.0, 0.4, 3.0], [0.0, 0.4]
    filled = {(0, 0), (1, 0), (2, 0), (0, 1), (2, 1)}  # (1, 1) is the gap between the fingers
    corner = lambda i, j, k: (i * len(ys) + j) * len(zs) + k
    quads = []
    for i, j in filled:
        quads += [[corner(i, j, k), corner(i + 1, j, k), corner(i + 1, j + 1, k), corner(i, j + 1, k)] for k in (0, 1)]
        sides = {(-1, 0): ((i, j), (i, j + 1)), (1, 0): ((i + 1, j), (i + 1, j + 1)),
                 (0, -1): ((i, j), (i + 1, j)), (0, 1): ((i, j + 1), (i + 1, j + 1))}
        quads += [[corner(*a, 0), corner(*b, 0), corner(*b, 1), corner(*a, 1)]
                  for (di, dj), (a, b) in sides.items() if (i + di, j + dj) not in filled]
    mesh = trimesh.Trimesh([[x, y, z] for x in xs for y in ys for z in zs],
                           [[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    trimesh.repair.fix_normals(mesh)
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=0.1)
    joints = [[-0.4, 0.2, 0.2], [-0.55, 0.6, 0.2], [-0.55, 2.8, 0.2], [0.2, 0.6, 0.2], [0.2, 2.8, 0.2]]
    names = ["palm", "thick", "thick_tip", "thin", "thin_tip"]
    return vertices, faces, Skeleton(np.array(joints), np.array([-1, 0, 1, 0, 3]), names)


def test_on_one_closed_surface_a_finger_is_not_bound_across_a_gap_narrower_than_the_solid_sees() -> None:
    # The fingers are 0.03 apart, less than one of the solid's voxels (3 / 64): the solid joins
    # them, the rays see the thin finger's front in the way.
    vertices, faces, skeleton = one_piece_hand(0.03)
    assert trimesh.Trimesh(vertices, faces).body_count == 1
    thick = (vertices[:, 0] < 0.07) & (vertices[:, 1] > 0.5) & (vertices[:, 1] < 2.9)
    weights = skinning_prior(vertices, faces, skeleton)
    # Measured: 1% bound to the thin finger's bones (by the solid, as for a hand of many parts: 29%).
    assert (weights[thick][:, 3:].sum(axis=1) > 0).mean() < 0.03


def test_a_precomputed_solid_gives_the_same_weights() -> None:
    vertices, faces, skeleton = two_fingers()
    vertices, faces = with_ring(vertices, faces)
    solid = solid_voxels(vertices, faces, RESOLUTION)
    np.testing.assert_array_equal(skinning_prior(vertices, faces, skeleton, solid),
                                  skinning_prior(vertices, faces, skeleton))


def test_weights_blend_across_a_joint_and_hold_to_one_bone_away_from_it() -> None:
    # A limb of radius 0.2 bent nowhere: joint 0 owns the lower bone, joint 1 the upper one.
    capsule = trimesh.creation.capsule(height=2.0, radius=0.2, count=[32, 32])
    vertices, faces = trimesh.remesh.subdivide_to_size(capsule.vertices, capsule.faces, max_edge=0.05)
    skeleton = Skeleton(np.array([[0, 0, -1.0], [0, 0, 0], [0, 0, 1.0]]), np.array([-1, 0, 1]), ["a", "b", "c"])
    weights = skinning_prior(vertices, faces, skeleton)
    assert weights.shape == (len(vertices), 3) and weights.dtype == np.float32
    np.testing.assert_allclose(weights.sum(axis=1), 1, atol=1e-6)
    height = vertices[:, 2]
    rings = [weights[np.abs(height - z) < 0.02, 1].mean() for z in np.linspace(-0.25, 0.25, 6)]
    assert np.all(np.diff(rings) > 0.05)  # the upper bone takes over gradually through the joint ...
    assert 0.3 < weights[np.abs(height) < 0.02, 1].mean() < 0.7  # ... about half way at the joint ...
    assert (weights[np.abs(height + 0.6) < 0.1] == [1, 0, 0]).all()  # ... and not at all half a bone away


def test_parts_and_vertices_no_bone_reaches_are_weighted_all_the_same() -> None:
    body = box([0, 0, 0], [2, 0.5, 0.5])
    floating = box([0.8, 1.0, 0], [1.2, 1.4, 0.4])  # 0.5 above the body: sees no bone
    fin = trimesh.Trimesh([[1.9, 0.5, 0.25], [2.1, 0.5, 0.25], [2.0, 0.9, 0.25], [2.0, 0.9, 0.1]],
                          [[0, 1, 2], [0, 1, 3]])  # two triangles on one edge: not manifold
    mesh = trimesh.util.concatenate([body, floating, fin])
    vertices = np.vstack([mesh.vertices, [[1.0, 0.25, 0.25]]])  # and a vertex in no triangle
    skeleton = Skeleton(np.array([[0.2, 0.25, 0.25], [1.8, 0.25, 0.25]]), np.array([-1, 0]), ["a", "b"])
    weights = skinning_prior(vertices, mesh.faces, skeleton)
    assert np.isfinite(weights).all() and (weights >= 0).all()
    np.testing.assert_allclose(weights.sum(axis=1), 1, atol=1e-6)
    # The floating box takes its nearest bone: mostly the one along the bar below it.
    top = len(body.vertices) + np.arange(len(floating.vertices))
    assert (weights[top].argmax(axis=1) == 0).mean() > 0.5


@requires_shared
def test_every_vertex_of_a_many_part_artist_model_is_weighted_near_the_artist() -> None:
    # A robot of 13 separate shells from the validation set.
    mesh = load_mesh(RIGGED / "godot_platformer_enemy.obj")
    skeleton, truth = read_rignet(RIGGED / "godot_platformer_enemy_rig.txt", len(mesh.vertices))
    assert mesh.to_trimesh().body_count > 10
    weights = skinning_prior(mesh.vertices, mesh.faces, skeleton)
    np.testing.assert_allclose(weights.sum(axis=1), 1, atol=1e-6)
    truth = truth.toarray()
    # Measured: L1 0.72 (the geodesic prior before it: 1.44), 66% bound to the artist's joint.
    assert np.abs(weights - truth).sum(axis=1).mean() < 0.8
    assert (weights.argmax(axis=1) == truth.argmax(axis=1)).mean() > 0.6


@requires_shared
def test_prior_follows_a_coiled_snake() -> None:
    # Its coils lie against each other, so straight lines cut across from one to the next.
    mesh = trimesh.load(RIGGED / "quaternius_Snake.obj", process=False)
    skeleton, truth = read_rignet(RIGGED / "quaternius_Snake_rig.txt", len(mesh.vertices))
    truth = truth.toarray()
    weights = skinning_prior(mesh.vertices, mesh.faces, skeleton)
    # Measured: 93% bound to the artist's joint, L1 0.74 (the artist blends the coils widely).
    assert (weights.argmax(axis=1) == truth.argmax(axis=1)).mean() > 0.9
    assert np.abs(weights - truth).sum(axis=1).mean() < 0.8


@requires_shared
def test_a_one_part_model_is_bound_as_blenders_bone_heat_binds_it() -> None:
    # A pineapple, one closed part, where the prior was furthest behind Blender's: its vertex normals
    # must be Blender's, each face counting alike rather than by its area.
    mesh = load_mesh(RIGGED / "quaternius_Pineapple.obj")
    skeleton, truth = read_rignet(RIGGED / "quaternius_Pineapple_rig.txt", len(mesh.vertices))
    truth = truth.toarray()
    weights = skinning_prior(mesh.vertices, mesh.faces, skeleton)
    # Measured: L1 0.35 and 76% bound to the artist's joint (with area-weighted normals: 0.45 and
    # 59%; Blender's own bone heat 0.22).
    assert np.abs(weights - truth).sum(axis=1).mean() < 0.4
    assert (weights.argmax(axis=1) == truth.argmax(axis=1)).mean() > 0.7


@requires_shared
def test_a_thin_wing_sees_its_bone_by_the_rays_where_the_solid_is_too_coarse() -> None:
    # A bat's wings are thin for the 64³ solid: segments from them to their bones leave the solid,
    # yet enter the surface through no triangle's front.
    mesh = load_mesh(RIGGED / "quaternius_Bat.obj")
    skeleton, truth = read_rignet(RIGGED / "quaternius_Bat_rig.txt", len(mesh.vertices))
    weights = skinning_prior(mesh.vertices, mesh.faces, skeleton)
    # Measured: L1 0.318 (by the solid alone 0.348, Blender's bone heat 0.217).
    assert np.abs(weights - truth.toarray()).sum(axis=1).mean() < 0.335
