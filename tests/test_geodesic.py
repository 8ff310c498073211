"""Volumetric geodesic distances and the skinning prior: paths stay inside the solid."""

from __future__ import annotations

import numpy as np
import trimesh

from conftest import RIGGED, requires_shared
from rigcli.io.rignet import read_rignet
from rigcli.preprocess import UnitCube
from rigcli.rig import Skeleton
from rigcli.skinning.geodesic import (
    geodesic_prior,
    owned_segments,
    segment_distances,
    volumetric_geodesic_distances,
    weights_from_distances,
)

VOXEL = 1 / 64  # the default resolution's voxel in the unit cube distances are measured in


def box(low: list[float], high: list[float]) -> trimesh.Trimesh:
    low, high = np.array(low), np.array(high)
    return trimesh.creation.box(high - low, trimesh.transformations.translation_matrix((low + high) / 2))


def two_fingers() -> tuple[np.ndarray, np.ndarray, Skeleton]:
    """A palm with a thick finger and a thin one, 0.2 apart, each with a bone along its middle.

    The inner side of the thick finger is nearer in space to the thin finger's bone than to its own.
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


def test_distance_across_the_gap_goes_round_through_the_palm() -> None:
    vertices, faces, skeleton = two_fingers()
    distances = volumetric_geodesic_distances(vertices, faces, skeleton)
    scale = UnitCube.fit(vertices).scale
    # Vertices on the inner side of the thick finger, up where the palm is far away.
    inner = (np.abs(vertices[:, 0] + 0.1) < 1e-9) & (vertices[:, 1] > 1.5) & (vertices[:, 1] < 2.5)
    assert inner.sum() > 10
    # Both bones are vertical, so the straight-line distance to them is horizontal.
    across = np.linalg.norm(vertices[inner][:, [0, 2]] - [0.2, 0.25], axis=1) * scale
    own = np.linalg.norm(vertices[inner][:, [0, 2]] - [-0.65, 0.2], axis=1) * scale
    assert (across < own).all()  # in space the thin finger's bone is nearer ...
    assert (distances[inner, 3] > 3 * across).all()  # ... but through the solid it is far round
    assert (np.abs(distances[inner, 1] - own) < 3 * VOXEL).all()  # and the own bone is straight across

    weights = weights_from_distances(vertices, faces, distances)
    assert (weights[inner].argmax(axis=1) == 1).all()
    assert (weights[inner, 3] == 0).all()
    # Past the last joints the leaves' bones carry on, so the tips are not left to their parents.
    tip = vertices[:, 1] > 2.85
    assert (weights[tip].argmax(axis=1) == np.where(vertices[tip, 0] < 0, 2, 4)).all()


def test_skipping_far_paths_leaves_the_weights_unchanged() -> None:
    vertices, faces, skeleton = two_fingers()
    full = weights_from_distances(vertices, faces, volumetric_geodesic_distances(vertices, faces, skeleton))
    np.testing.assert_array_equal(geodesic_prior(vertices, faces, skeleton), full)


def test_weights_are_a_partition_of_unity_with_every_vertex_bound() -> None:
    vertices, faces, skeleton = two_fingers()
    weights = geodesic_prior(vertices, faces, skeleton)
    assert weights.shape == (len(vertices), len(skeleton)) and weights.dtype == np.float32
    assert (weights >= 0).all()
    np.testing.assert_allclose(weights.sum(axis=1), 1, atol=1e-6)
    assert (weights.max(axis=1) > 0.25).all()
    # Sparse: far joints drop out, so the thin finger's tip does not touch the thick finger.
    assert (weights[vertices[:, 0] < -0.2, 4] == 0).all()


def test_weights_blend_across_a_joint_and_hold_to_one_bone_away_from_it() -> None:
    # A limb of radius 0.2 bent nowhere: joint 0 owns the lower bone, joint 1 the upper one.
    capsule = trimesh.creation.capsule(height=2.0, radius=0.2, count=[32, 32])
    vertices, faces = trimesh.remesh.subdivide_to_size(capsule.vertices, capsule.faces, max_edge=0.05)
    skeleton = Skeleton(np.array([[0, 0, -1.0], [0, 0, 0], [0, 0, 1.0]]), np.array([-1, 0, 1]), ["a", "b", "c"])
    weights = geodesic_prior(vertices, faces, skeleton)
    height = vertices[:, 2]
    rings = [weights[np.abs(height - z) < 0.02, 1].mean() for z in np.linspace(-0.25, 0.25, 6)]
    assert np.all(np.diff(rings) > 0.05)  # the upper bone takes over gradually through the joint ...
    assert 0.3 < weights[np.abs(height) < 0.02, 1].mean() < 0.7  # ... about half way at the joint ...
    assert (weights[np.abs(height + 0.6) < 0.1] == [1, 0, 0]).all()  # ... and not at all half a bone away


def test_floating_parts_get_finite_distances_through_a_bridge() -> None:
    body = box([0, 0, 0], [2, 0.5, 0.5])
    floating = box([0.8, 1.0, 0], [1.2, 1.4, 0.4])  # 0.5 above the body, no bone inside
    mesh = trimesh.util.concatenate([body, floating])
    skeleton = Skeleton(np.array([[0.2, 0.25, 0.25], [1.8, 0.25, 0.25]]), np.array([-1, 0]), ["a", "b"])
    distances = volumetric_geodesic_distances(mesh.vertices, mesh.faces, skeleton)
    assert np.isfinite(distances).all()
    # The floating box sits right above bone a, which runs along the body's axis.
    # It hangs on one bridge, so a path may have to cross the whole box after it.
    top = len(body.vertices) + np.arange(len(floating.vertices))
    scale = UnitCube.fit(mesh.vertices).scale
    straight = np.linalg.norm(mesh.vertices[top][:, 1:] - [0.25, 0.25], axis=1) * scale
    across = np.linalg.norm(floating.extents) * scale
    assert (distances[top, 0] >= straight).all()  # a bridge is never shorter than the gap it spans
    assert (distances[top, 0] < straight + across + 2 * VOXEL).all()  # plus the grid's own error


def test_a_joint_outside_the_solid_still_reaches_it() -> None:
    mesh = box([0, 0, 0], [2, 0.5, 0.5])
    # The root floats a whole unit above the bar.
    skeleton = Skeleton(np.array([[1.0, 1.5, 0.25], [1.0, 0.25, 0.25]]), np.array([-1, 0]), ["up", "in"])
    distances = volumetric_geodesic_distances(mesh.vertices, mesh.faces, skeleton)
    assert np.isfinite(distances).all() and (distances > 0).all()


@requires_shared
def test_prior_follows_a_coiled_snake_better_than_straight_lines() -> None:
    # Its coils lie against each other, so straight lines cut across from one to the next.
    mesh = trimesh.load(RIGGED / "quaternius_Snake.obj", process=False)
    skeleton, truth = read_rignet(RIGGED / "quaternius_Snake_rig.txt", len(mesh.vertices))
    truth = truth.toarray()
    prior = geodesic_prior(mesh.vertices, mesh.faces, skeleton)
    cube = UnitCube.fit(mesh.vertices)
    vertices, joints = cube.apply(mesh.vertices), cube.apply(skeleton.joints)
    to_joints = weights_from_distances(mesh.vertices, mesh.faces, np.linalg.norm(vertices[:, None] - joints[None], axis=2))
    to_bones = weights_from_distances(mesh.vertices, mesh.faces,
                                      segment_distances(vertices, *owned_segments(joints, skeleton.parents)))

    def l1(weights: np.ndarray) -> float:
        return float(np.abs(weights - truth).sum(axis=1).mean())

    def agreement(weights: np.ndarray) -> float:
        return float((weights.argmax(axis=1) == truth.argmax(axis=1)).mean())

    # Measured at the defaults: 85% of vertices bound to the artist's joint against 84% by straight
    # lines, and L1 0.34 (0.33 to bones: the blending over the surface, which follows the coils
    # either way, evens out the rest) against 1.28 to joints.
    assert agreement(prior) > 0.8
    assert agreement(prior) > agreement(to_bones) + 0.01
    assert l1(prior) < 0.4
    assert l1(prior) < l1(to_joints) - 0.5
