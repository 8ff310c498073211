"""Pose augmentation: a rig posed by its own skeleton is a new rest shape with exact ground truth.

Linear blend skinning moves the vertices and the same transforms move the joints, so the posed
mesh, its skeleton and its (unchanged) weights agree exactly; a few artist rigs give many shapes.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rigcli.rig import Mesh, Rig, Skeleton
from rigcli.skinning.lbs import linear_blend_skinning, pose_transforms, random_pose

# Artists' rest poses differ mostly in how limbs bend; 35 degrees at a free limb joint keeps linear
# blend skinning's collapse at the bend small.
MAX_ANGLE_DEGREES = 35.0

# Share of a rotation left about the bone's own axis: joints mostly bend, twisting little.
TWIST = 0.25


def pose_rig(rig: Rig, rng: np.random.Generator) -> Rig:
    """The rig in a random plausible pose, taken as its new rest pose: vertices and joints moved, weights kept."""
    skeleton = rig.skeleton
    transforms = pose_transforms(skeleton, plausible_pose(rig, rng))
    vertices = linear_blend_skinning(rig.mesh.vertices, rig.weights, transforms)
    # A joint turns about itself, so it is moved by its parent's chain alone: its own transform does that.
    joints = np.einsum("jab,jb->ja", transforms[:, :3, :3], skeleton.joints) + transforms[:, :3, 3]
    mesh = Mesh.from_arrays(vertices, rig.mesh.faces, name=rig.mesh.name)
    return Rig(mesh, Skeleton(joints, skeleton.parents, skeleton.names), rig.weights)


def plausible_pose(rig: Rig, rng: np.random.Generator) -> np.ndarray:
    """Local rotations `(J,3,3)`: `random_pose`'s, damped where a joint carries much of the mesh
    (a spine turning 35 degrees is a contortion, a wrist is not) and mostly bending across the bone."""
    skeleton = rig.skeleton
    rotvecs = Rotation.from_matrix(random_pose(skeleton, rng, MAX_ANGLE_DEGREES)).as_rotvec()
    axes = bone_directions(skeleton)
    twist = np.sum(rotvecs * axes, axis=1, keepdims=True) * axes
    rotvecs = rotvecs - (1.0 - TWIST) * twist
    return Rotation.from_rotvec(rotvecs * (1.0 - carried_share(rig))[:, None]).as_matrix()


def bone_directions(skeleton: Skeleton) -> np.ndarray:
    """Unit direction `(J,3)` of the bone each joint turns: to its children's mean, or from its
    parent for a leaf; zero where that is undefined (a root whose children balance out)."""
    joints, parents = skeleton.joints, skeleton.parents
    children_sum = np.zeros_like(joints)
    children_count = np.zeros(len(joints))
    child = np.flatnonzero(parents >= 0)
    np.add.at(children_sum, parents[child], joints[child])
    np.add.at(children_count, parents[child], 1.0)
    towards_children = children_sum / children_count.clip(min=1.0)[:, None] - joints
    from_parent = joints - joints[parents.clip(min=0)]
    directions = np.where((children_count > 0)[:, None], towards_children, from_parent)
    length = np.linalg.norm(directions, axis=1, keepdims=True)
    return np.divide(directions, length, out=np.zeros_like(directions), where=length > 1e-12)


def carried_share(rig: Rig) -> np.ndarray:
    """Share `(J,)` of the mesh each joint's rotation moves: its subtree's weight over all vertices."""
    skeleton = rig.skeleton
    share = np.asarray(rig.weights.sum(axis=0)).ravel() / len(rig.mesh.vertices)
    for joint in skeleton.topological_order()[::-1]:  # children before parents: sum subtrees upward
        if skeleton.parents[joint] >= 0:
            share[skeleton.parents[joint]] += share[joint]
    return share.clip(0.0, 1.0)
