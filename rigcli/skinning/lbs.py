"""Forward kinematics and linear blend skinning on rest-pose skeletons.

A pose is one rotation per joint, about that joint's rest position, in the rest frame's axes
(generated skeletons have no bone orientations, so the rest frame is the only frame they share).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
from scipy.spatial.transform import Rotation

from rigcli.rig import Skeleton


def pose_transforms(skeleton: Skeleton, local_rotations: np.ndarray) -> np.ndarray:
    """World skinning matrices `(J,4,4)`: each joint's rotation about its rest position, applied
    after its ancestors' rotations have moved it; the identity pose gives identity matrices."""
    rotations = np.asarray(local_rotations, np.float64)
    if rotations.shape != (len(skeleton), 3, 3):
        raise ValueError(f"expected rotations of shape {(len(skeleton), 3, 3)}, got {rotations.shape}")
    local = np.tile(np.eye(4), (len(skeleton), 1, 1))
    local[:, :3, :3] = rotations
    local[:, :3, 3] = skeleton.joints - np.einsum("jab,jb->ja", rotations, skeleton.joints)
    world = np.empty_like(local)
    for joint in skeleton.topological_order():
        parent = skeleton.parents[joint]
        world[joint] = local[joint] if parent < 0 else world[parent] @ local[joint]
    return world


def linear_blend_skinning(
    vertices: np.ndarray,
    weights: np.ndarray | scipy.sparse.spmatrix,
    transforms: np.ndarray,
) -> np.ndarray:
    """Posed vertices `(V,3)`: each vertex moved by the weighted sum of its joints' `(J,4,4)` transforms."""
    vertices = np.asarray(vertices, np.float64)
    affine = np.asarray(transforms, np.float64)[:, :3, :].reshape(len(transforms), 12)
    # Blending the matrices first costs one (V,J)x(J,12) product, sparse or dense alike.
    blended = np.asarray(weights @ affine).reshape(-1, 3, 4)
    return np.einsum("vab,vb->va", blended[:, :, :3], vertices) + blended[:, :, 3]


def random_pose(skeleton: Skeleton, rng: np.random.Generator, max_angle_degrees: float = 30.0) -> np.ndarray:
    """Rotations `(J,3,3)` about uniformly random axes by up to `max_angle_degrees`; the root keeps
    the identity, since turning the whole model is a change of orientation, not a pose."""
    axes = rng.normal(size=(len(skeleton), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(rng.uniform(0.0, max_angle_degrees, size=len(skeleton)))
    angles[skeleton.root] = 0.0
    return Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
