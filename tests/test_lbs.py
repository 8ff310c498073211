"""Forward kinematics and linear blend skinning: rotations about joints, composed down the chain."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from conftest import RIGGED, requires_shared
from rigcli.io.rignet import read_rignet
from rigcli.rig import Skeleton
from rigcli.skinning.lbs import linear_blend_skinning, pose_transforms, random_pose

QUARTER_TURN_Z = Rotation.from_euler("z", 90, degrees=True).as_matrix()


def chain() -> Skeleton:
    """Three joints along x: root at the origin, then (1,0,0), then (2,0,0)."""
    joints = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    return Skeleton(joints, np.array([-1, 0, 1]), ["root", "elbow", "hand"])


def rotations(**turns: np.ndarray) -> np.ndarray:
    pose = np.tile(np.eye(3), (3, 1, 1))
    for index, name in enumerate(chain().names):
        pose[index] = turns.get(name, np.eye(3))
    return pose


@requires_shared
def test_identity_pose_leaves_a_real_mesh_unchanged() -> None:
    vertices = trimesh.load(RIGGED / "quaternius_Wolf.obj", process=False).vertices
    skeleton, weights = read_rignet(RIGGED / "quaternius_Wolf_rig.txt", len(vertices))
    transforms = pose_transforms(skeleton, np.tile(np.eye(3), (len(skeleton), 1, 1)))
    np.testing.assert_allclose(transforms, np.tile(np.eye(4), (len(skeleton), 1, 1)), atol=1e-12)
    np.testing.assert_allclose(linear_blend_skinning(vertices, weights, transforms), vertices, atol=1e-9)


def test_quarter_turn_of_the_middle_joint_swings_the_hand() -> None:
    transforms = pose_transforms(chain(), rotations(elbow=QUARTER_TURN_Z))
    vertices = np.array([[3.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]])
    weights = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 0.5, 0.5]])
    posed = linear_blend_skinning(vertices, weights, transforms)
    # (3,0,0) turns about the elbow at (1,0,0) to (1,2,0); the root's vertex stays.
    np.testing.assert_allclose(posed, [[1, 2, 0], [0.5, 0, 0], [1, 2, 0]], atol=1e-12)


def test_rotations_compose_down_the_chain() -> None:
    transforms = pose_transforms(chain(), rotations(root=QUARTER_TURN_Z, elbow=QUARTER_TURN_Z))
    hand = linear_blend_skinning(np.array([[3.0, 0, 0]]), np.array([[0, 0, 1.0]]), transforms)
    # About the elbow to (1,2,0), then the whole arm about the origin to (-2,1,0).
    np.testing.assert_allclose(hand, [[-2, 1, 0]], atol=1e-12)
    # Weights blend the transforms linearly: half root, half hand lands halfway.
    halfway = linear_blend_skinning(np.array([[3.0, 0, 0]]), np.array([[0.5, 0, 0.5]]), transforms)
    np.testing.assert_allclose(halfway, [[(0 - 2) / 2, (3 + 1) / 2, 0]], atol=1e-12)


@requires_shared
def test_sparse_and_dense_weights_pose_alike() -> None:
    vertices = trimesh.load(RIGGED / "godot_platformer_enemy.obj", process=False).vertices
    skeleton, weights = read_rignet(RIGGED / "godot_platformer_enemy_rig.txt", len(vertices))
    transforms = pose_transforms(skeleton, random_pose(skeleton, np.random.default_rng(1)))
    sparse = linear_blend_skinning(vertices, weights, transforms)
    np.testing.assert_allclose(sparse, linear_blend_skinning(vertices, weights.toarray(), transforms))
    assert np.abs(sparse - vertices).max() > 1e-3 * np.ptp(vertices)


def test_random_pose_is_seeded_bounded_and_keeps_the_root() -> None:
    pose = random_pose(chain(), np.random.default_rng(7), max_angle_degrees=20)
    np.testing.assert_array_equal(pose, random_pose(chain(), np.random.default_rng(7), max_angle_degrees=20))
    np.testing.assert_allclose(pose @ pose.transpose(0, 2, 1), np.tile(np.eye(3), (3, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(pose), 1.0)
    angles = np.degrees(Rotation.from_matrix(pose).magnitude())
    assert angles[0] == 0 and (angles[1:] > 0).all() and (angles <= 20 + 1e-9).all()


def test_wrong_rotation_count_is_refused() -> None:
    with pytest.raises(ValueError, match="rotations of shape"):
        pose_transforms(chain(), np.tile(np.eye(3), (2, 1, 1)))
