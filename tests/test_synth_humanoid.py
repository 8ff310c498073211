"""The procedural humanoid family: valid, watertight, weighted, joints inside, mirrored, posed, repeatable."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rigcli.data.synth.body import body_mesh
from rigcli.data.synth.draft import Draft, SynthSample, finish
from rigcli.data.synth.humanoid import POSES, humanoid, sample_humanoid
from rigcli.rig import Skeleton

SEEDS = range(30)


def draft_and_sample(seed: int) -> tuple[Draft, SynthSample]:
    rng = np.random.default_rng(seed)
    draft = sample_humanoid(rng)
    return draft, finish(draft, rng, seed)


@pytest.fixture(scope="module")
def made() -> list[tuple[Draft, SynthSample]]:
    return [draft_and_sample(seed) for seed in SEEDS]


def inside(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Whether each point is inside the closed mesh: a ray from it towards +X crosses it an odd
    number of times (trimesh's `contains` needs rtree, which is not installed)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    ab, ac = b - a, c - a
    det = ab[:, 1] * ac[:, 2] - ab[:, 2] * ac[:, 1]
    crossings = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for point in points:
            q = point - a
            u = (q[:, 1] * ac[:, 2] - q[:, 2] * ac[:, 1]) / det
            v = (ab[:, 1] * q[:, 2] - ab[:, 2] * q[:, 1]) / det
            x = a[:, 0] + u * ab[:, 0] + v * ac[:, 0]
            crossings.append(np.count_nonzero((u >= 0) & (v >= 0) & (u + v <= 1) & (x > point[0])))
    return np.array(crossings) % 2 == 1


def side(skeleton: Skeleton, prefix: str) -> dict[str, np.ndarray]:
    return {n[len(prefix):]: p for n, p in zip(skeleton.names, skeleton.joints) if n.startswith(prefix)}


def test_skeletons_are_valid_trees_of_15_to_100_bones(made) -> None:
    for draft, sample in made:
        assert draft.category == "humanoid"
        assert 15 <= len(draft.skeleton.bones) <= 100
        assert draft.skeleton.names[draft.skeleton.root] == "hips"
        assert "character" in draft.tags
    counts = [len(draft.skeleton.bones) for draft, _ in made]
    assert min(counts) < 30 and max(counts) > 45  # minimal figures and fingered, dressed ones


def test_meshes_are_watertight_and_every_vertex_is_fully_weighted(made) -> None:
    for _, sample in made:
        mesh = sample.rig.mesh
        assert trimesh.Trimesh(mesh.vertices, mesh.faces).is_watertight, sample.seed
        weights = sample.rig.dense_weights()
        np.testing.assert_allclose(weights.sum(axis=1), 1.0)
        assert (weights >= 0).all()
        # Every joint is the strongest influence somewhere, or its bone would be unlearnable.
        assert len(np.unique(weights.argmax(axis=1))) >= 0.95 * len(sample.rig.skeleton)


def test_joints_lie_inside_the_body(made) -> None:
    for _, sample in made:
        skeleton = sample.rig.skeleton
        inner = np.array([len(skeleton.children(j)) > 0 for j in range(len(skeleton))])
        vertices, faces = sample.rig.mesh.vertices, sample.rig.mesh.faces
        within = inside(vertices, faces, skeleton.joints)
        assert not inside(vertices, faces, vertices.max(axis=0, keepdims=True) + 0.01).any()
        assert within[inner].mean() >= 0.9, (sample.seed, np.array(skeleton.names)[inner & ~within])
        assert within.mean() >= 0.8, sample.seed


def test_every_pose_appears_with_its_arm_angle(made) -> None:
    seen = set()
    for draft, _ in made:
        (pose,) = set(draft.tags) & set(POSES)
        seen.add(pose)
        left = side(draft.skeleton, "left_")
        arm = left["wrist"] - left["shoulder"]
        drop = np.degrees(np.arctan2(-arm[1], np.hypot(arm[0], arm[2])))
        low, high = {"t_pose": (-1, 1), "a_pose": (28, 52), "relaxed_pose": (60, 90)}[pose]
        assert low <= drop <= high, (draft.tags, drop)
    assert seen == set(POSES)


def test_right_side_mirrors_the_left(made) -> None:
    for draft, _ in made:
        left, right = side(draft.skeleton, "left_"), side(draft.skeleton, "right_")
        assert left.keys() == right.keys() and {"shoulder", "elbow", "wrist", "hip", "knee"} <= left.keys()
        for name, position in left.items():
            np.testing.assert_array_equal(right[name], position * (-1, 1, 1))
        assert left["wrist"][0] > left["elbow"][0] > left["shoulder"][0] > 0  # the left arm is on +X


def test_same_seed_same_model() -> None:
    (draft_a, sample_a), (draft_b, sample_b) = draft_and_sample(7), draft_and_sample(7)
    assert draft_a.tags == draft_b.tags and draft_a.skeleton.names == draft_b.skeleton.names
    np.testing.assert_array_equal(sample_a.rig.mesh.vertices, sample_b.rig.mesh.vertices)
    np.testing.assert_array_equal(sample_a.rig.skeleton.joints, sample_b.rig.skeleton.joints)
    assert draft_and_sample(8)[1].rig.mesh.vertices.shape != sample_a.rig.mesh.vertices.shape


def test_mannequin_is_a_plain_t_pose_adult() -> None:
    draft = humanoid(height=1.8)
    skeleton = draft.skeleton
    assert "t_pose" in draft.tags and not any("index" in n for n in skeleton.names)
    vertices, _ = body_mesh(draft.shapes, voxel=0.03, blend=draft.blend)
    assert abs(vertices[:, 1].max() - vertices[:, 1].min() - 1.8) < 0.08
    left = side(skeleton, "left_")
    assert left["wrist"][1] == left["shoulder"][1]
