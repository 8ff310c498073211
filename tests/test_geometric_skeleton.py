"""The template-free geometric skeleton: close to the truth on procedural models, valid on odd input."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rigcli.data.synth.generate import generate
from rigcli.eval.skeleton import skeleton_metrics
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skeleton.geometric import RESOLUTION, geometric_skeleton


def bone_degrees(skeleton: Skeleton) -> np.ndarray:
    return np.bincount(skeleton.bones.ravel(), minlength=len(skeleton))


def inside_bounds(joints: np.ndarray, vertices: np.ndarray) -> bool:
    """Within the mesh's bounding box, give or take the voxel by which the solid overlaps the surface."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    voxel = (high - low).max() / RESOLUTION
    return bool(((joints >= low - voxel) & (joints <= high + voxel)).all())


# Each bound leaves a margin over the curve skeleton's CD-J2J on that family's model.
@pytest.mark.parametrize("family, seed, bound", [("humanoid", 0, 6.0), ("quadruped", 1, 5.0)])
def test_procedural_model_skeleton_is_close_to_its_truth(family: str, seed: int, bound: float) -> None:
    rig = generate(seed, family).rig
    skeleton = geometric_skeleton(rig.mesh.vertices, rig.mesh.faces)
    assert 10 <= len(skeleton) <= 100
    assert skeleton.names[0] == "joint0"
    assert inside_bounds(skeleton.joints, rig.mesh.vertices)
    metrics = skeleton_metrics(skeleton, rig.skeleton, UnitCube.fit(rig.mesh.vertices))
    assert metrics["cd_j2j"] < bound


def test_thin_box_gives_one_chain_along_it() -> None:
    box = trimesh.creation.box((1.0, 0.08, 0.08))
    skeleton = geometric_skeleton(box.vertices, box.faces)
    assert len(skeleton) >= 3
    assert bone_degrees(skeleton).max() <= 2
    assert np.ptp(skeleton.joints[:, 0]) > 0.8
    assert np.abs(skeleton.joints[:, 1:]).max() < 0.04


@pytest.mark.parametrize(
    "mesh",
    [
        trimesh.Trimesh(1e-3 * np.vstack([np.zeros(3), np.eye(3)]), [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
        trimesh.creation.icosphere(),
        # Two separate bars four voxels square: scikit-image's thinning erases such pieces outright.
        trimesh.util.concatenate([trimesh.creation.box((1, 0.1, 0.1)).apply_translation((0, y, 0)) for y in (0, 1)]),
    ],
    ids=["tiny tetrahedron", "ball", "two bars"],
)
def test_odd_input_still_gives_a_valid_skeleton(mesh: trimesh.Trimesh) -> None:
    skeleton = geometric_skeleton(mesh.vertices, mesh.faces)
    assert len(skeleton) >= 2
    assert inside_bounds(skeleton.joints, mesh.vertices)
