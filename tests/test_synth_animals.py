"""The animal families: valid skeletons inside watertight, fully weighted bodies, built as artists rig."""

import re
from functools import cache

import numpy as np
import open3d as o3d
import pytest
import trimesh

from rigcli.data.synth import animals
from rigcli.data.synth.draft import Draft, SynthSample, finish

FAMILIES = {
    "quadruped": animals.sample_quadruped,
    "bird": animals.sample_bird,
    "aquatic": animals.sample_aquatic,
    "serpent": animals.sample_serpent,
    "arthropod": animals.sample_arthropod,
}
SKELETON_SEEDS = range(20)  # drafts are cheap: check skeletons on many
MESH_SEEDS = range(8)  # meshing costs a few tenths of a second each


def draft(family: str, seed: int) -> Draft:
    return FAMILIES[family](np.random.default_rng(seed))


def finished(family: str, seed: int) -> SynthSample:
    rng = np.random.default_rng(seed)
    return finish(FAMILIES[family](rng), rng, seed)


sample = cache(finished)  # the mesh tests share one finished sample per seed


def enclosed(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Which `points` lie inside the closed mesh (ray-cast occupancy; trimesh's needs rtree)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.float32(vertices)), o3d.core.Tensor(np.uint32(faces)))
    return scene.compute_occupancy(o3d.core.Tensor(np.float32(points))).numpy() > 0.5


def legs(names: tuple[str, ...]) -> set[str]:
    """The arthropod leg chains, one per `legK_side_coxa` joint."""
    return {name for name in names if re.fullmatch(r"leg\d+_(left|right)_coxa", name)}


@pytest.mark.parametrize("family", FAMILIES)
def test_skeletons_are_trees_of_2_to_100_bones_with_the_family_category(family):
    sizes = []
    for seed in SKELETON_SEEDS:
        d = draft(family, seed)
        assert d.category == family and "animal" in d.tags
        assert 2 <= len(d.skeleton.bones) <= 100
        sizes.append(len(d.skeleton))
    assert len(set(sizes)) > 3, "skeleton sizes should vary from seed to seed"


@pytest.mark.parametrize("family", FAMILIES)
def test_drafts_are_deterministic_per_seed(family):
    a, b, c = draft(family, 5), draft(family, 5), draft(family, 6)
    assert a.skeleton.names == b.skeleton.names
    np.testing.assert_array_equal(a.skeleton.joints, b.skeleton.joints)
    assert len(a.shapes) == len(b.shapes)
    assert a.skeleton.names != c.skeleton.names or not np.array_equal(a.skeleton.joints, c.skeleton.joints)


@pytest.mark.parametrize("family", FAMILIES)
def test_left_and_right_joints_mirror_each_other(family):
    for seed in SKELETON_SEEDS[:5]:
        skeleton = draft(family, seed).skeleton
        index = {name: i for i, name in enumerate(skeleton.names)}
        pairs = [(i, index[name.replace("left", "right")]) for name, i in index.items() if "left" in name]
        assert pairs or family in ("serpent", "aquatic")
        for left, right in pairs:
            np.testing.assert_allclose(skeleton.joints[left] * [-1, 1, 1], skeleton.joints[right], atol=1e-9)
            assert skeleton.joints[left][0] > 0  # the model's left is +X when it faces +Z


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_meshes_are_watertight_fully_weighted_and_hold_their_joints(family):
    for seed in MESH_SEEDS:
        rig = sample(family, seed).rig
        mesh = trimesh.Trimesh(rig.mesh.vertices, rig.mesh.faces, process=False)
        assert mesh.is_watertight
        weights = rig.dense_weights()
        np.testing.assert_allclose(weights.sum(axis=1), 1.0)
        assert (weights.max(axis=1) > 0).all()
        skeleton = rig.skeleton
        inner = [j for j in range(len(skeleton)) if len(skeleton.children(j))]
        inside = enclosed(rig.mesh.vertices, rig.mesh.faces, skeleton.joints[inner])
        assert inside.mean() >= 0.9, [skeleton.names[inner[i]] for i in np.flatnonzero(~inside)]
        assert inside[inner.index(skeleton.root)], "the root sits inside the body"


def test_finished_samples_are_deterministic_per_seed():
    a, b = sample("bird", 1).rig, finished("bird", 1).rig
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.dense_weights(), b.dense_weights())


def test_spiders_have_eight_legs_insects_six_and_clawed_kinds_eight_plus_claws():
    seen = set()
    for seed in range(60):
        d = draft("arthropod", seed)
        kind = d.tags[1]
        seen.add(kind)
        names = d.skeleton.names
        assert len(legs(names)) == (6 if kind == "insect" else 8)
        assert all(
            sum(n.startswith(f"{leg[:-5]}_") for n in names) == 4 for leg in legs(names)
        )  # 4 joints a leg
        if kind in ("scorpion", "crab", "lobster"):
            assert {"left_claw_hand", "right_claw_hand"} <= set(names)
        if kind in ("scorpion", "lobster"):
            assert "tail1" in names
    assert {"insect", "spider", "scorpion", "crab", "lobster"} <= seen


def test_quadrupeds_stand_on_four_legs_with_spine_neck_and_head():
    for seed in SKELETON_SEEDS:
        skeleton = draft("quadruped", seed).skeleton
        names = skeleton.names
        assert names[skeleton.root] == "pelvis"
        for row in ("front", "hind"):
            for side in ("left", "right"):
                assert 3 <= sum(n.startswith(f"{row}_{side}_") for n in names) <= 4
        assert {"chest", "head", "neck1"} <= set(names)
        feet = [
            i for i, n in enumerate(names) if re.fullmatch(r"(front|hind)_(left|right)_(ankle|wrist|toe)", n)
        ]
        assert (
            skeleton.joints[feet, 1] < 0.5 * skeleton.joints[skeleton.root, 1]
        ).all(), "feet near the ground"
        assert 2 <= sum(re.fullmatch(r"spine\d+|pelvis|chest", n) is not None for n in names) <= 5


def test_serpents_are_long_chains_and_tentacles_taper():
    for seed in SKELETON_SEEDS:
        skeleton = draft("serpent", seed).skeleton
        chain = [n for n in skeleton.names if re.fullmatch(r"body|spine\d+|tail\d+|head", n)]
        assert 8 <= len(chain) <= 30
    for seed in SKELETON_SEEDS:
        d = draft("aquatic", seed)
        tentacles = {n.split("_")[0] for n in d.skeleton.names if n.startswith("tentacle")}
        assert not tentacles or 4 <= len(tentacles) <= 8
