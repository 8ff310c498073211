"""Training data: pose augmentation, curation, the glTF rig reader, the shard builder, loader and stats."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import PIL.Image
import pytest
import scipy.sparse
import trimesh
from click.testing import CliRunner
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from conftest import RIGGED, TRAIN, requires_shared
from rigcli.cli.data import command as data_command
from rigcli.data.augment import MAX_ANGLE_DEGREES, plausible_pose, pose_rig
from rigcli.data.build import build_dataset, find_jobs, licence_family
from rigcli.data.curate import Curation, Rejected, clean_rig, fingerprint
from rigcli.data.dataset import is_held_out, iter_samples
from rigcli.data.stats import histogram
from rigcli.data.synth.body import body_mesh, shape_weights
from rigcli.data.synth.draft import SkeletonBuilder
from rigcli.errors import RigcliError
from rigcli.io.gltf_rig import read_gltf_rig
from rigcli.io.mesh import load_mesh
from rigcli.io.npz import Sample, write_articulation_npz
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.sample import prepare_points
from rigcli.rig import Mesh, Rig, Skeleton

TRAIN_RIGS = ["assimp_dwarf", "bw_Wolf_dae", "bw_rat"]


def figure(arm: float = 0.6, leg: float = 0.8) -> Rig:
    """A 15-joint capsule figure with exact weights, built in milliseconds."""
    builder = SkeletonBuilder()
    hips = builder.add("hips", None, (0, 1.0, 0), 0.15)
    chest = builder.add("chest", hips, (0, 1.4, 0), 0.14)
    builder.add("head", chest, (0, 1.75, 0), 0.12)
    for side, x in (("l", 1.0), ("r", -1.0)):
        arm_joints = [(x * (0.2 + arm * t), 1.4, 0) for t in (0, 0.5, 1)]
        leg_joints = [(x * 0.12, 0.95, 0), (x * 0.12, 0.95 - leg / 2, 0), (x * 0.12, 0.95 - leg, 0.05)]
        builder.chain(f"{side}_arm", chest, arm_joints, 0.06)
        builder.chain(f"{side}_leg", hips, leg_joints, 0.08)
    shapes = builder.capsules()
    vertices, faces = body_mesh(shapes, voxel=0.04, blend=0.03)
    weights = shape_weights(vertices, shapes, len(builder.names), falloff=0.03)
    return Rig(Mesh.from_arrays(vertices, faces), builder.skeleton(), scipy.sparse.csr_matrix(weights))


def chain_on(rig: Rig, joint_count: int) -> Rig:
    """`rig`'s mesh on a straight chain of `joint_count` joints, every vertex on the first."""
    joints = np.linspace([0, 0, 0], [0, 2, 0], joint_count)
    weights = np.zeros((len(rig.mesh.vertices), joint_count))
    weights[:, 0] = 1.0
    skeleton = Skeleton(joints, np.arange(joint_count) - 1, [f"j{i}" for i in range(joint_count)])
    return Rig(rig.mesh, skeleton, weights)


def with_weights(rig: Rig, weights: scipy.sparse.spmatrix) -> Rig:
    return Rig(rig.mesh, rig.skeleton, weights)


# Pose augmentation.


def test_posing_moves_the_mesh_rigidly_with_each_joint_and_keeps_the_weights() -> None:
    rig = figure()
    posed = pose_rig(rig, np.random.default_rng(3))
    assert np.abs(posed.mesh.vertices - rig.mesh.vertices).max() > 0.05
    assert np.array_equal(posed.mesh.faces, rig.mesh.faces)
    assert (posed.weights != rig.weights).nnz == 0
    assert posed.skeleton.names == rig.skeleton.names
    assert np.array_equal(posed.skeleton.parents, rig.skeleton.parents)

    weights = rig.dense_weights()
    root_only = weights[:, rig.skeleton.root] > 1 - 1e-12
    assert root_only.any()
    np.testing.assert_allclose(posed.mesh.vertices[root_only], rig.mesh.vertices[root_only], atol=1e-12)
    moved_joints = 0
    for joint in range(len(rig.skeleton)):
        # A joint, its children and the vertices it alone moves turn as one rigid body.
        owned = np.flatnonzero(weights[:, joint] > 1 - 1e-12)
        if len(owned) < 3:
            continue
        body = [joint, *rig.skeleton.children(joint)]
        before = np.vstack([rig.skeleton.joints[body], rig.mesh.vertices[owned]])
        after = np.vstack([posed.skeleton.joints[body], posed.mesh.vertices[owned]])
        np.testing.assert_allclose(pdist(after), pdist(before), atol=1e-9)
        moved_joints += not np.allclose(after, before)
    assert moved_joints >= 4


def test_joints_carrying_more_of_the_body_turn_less() -> None:
    rig = figure()
    rng = np.random.default_rng(0)
    angles = np.mean([Rotation.from_matrix(plausible_pose(rig, rng)).magnitude() for _ in range(50)], axis=0)
    names = rig.skeleton.names
    assert angles[names.index("hips")] == 0.0
    assert angles[names.index("chest")] < 0.8 * angles[names.index("l_arm2")]
    assert np.degrees(angles.max()) < MAX_ANGLE_DEGREES


def test_the_same_seed_gives_the_same_pose() -> None:
    rig = figure()
    first = pose_rig(rig, np.random.default_rng(7)).mesh.vertices
    again = pose_rig(rig, np.random.default_rng(7)).mesh.vertices
    other = pose_rig(rig, np.random.default_rng(8)).mesh.vertices
    assert np.array_equal(first, again) and not np.allclose(first, other)


# Curation.


def curate(samples: list[Sample]) -> tuple[list[Sample], Curation]:
    """The samples kept, as the dataset builder keeps them: each cleaned (in its worker), then
    admitted unless it duplicates an earlier one."""
    curation, kept = Curation(), []
    for sample in samples:
        try:
            rig, renormalized = clean_rig(sample.rig)
        except Rejected as rejected:
            curation.drop(sample.uuid, rejected.reason)
            continue
        if curation.admit(sample.uuid, fingerprint(rig), renormalized):
            kept.append(Sample(rig, sample.points, sample.uuid, sample.category))
    return kept, curation


def test_curation_drops_duplicates_bad_bone_counts_and_bad_weights() -> None:
    base, other = figure(), figure(leg=0.7)
    weights = base.dense_weights()
    slightly_low = other.dense_weights()
    slightly_low[10] *= 0.9995
    rescaled_mesh = Mesh.from_arrays(base.mesh.vertices * 2 + 5, base.mesh.faces)
    rescaled = Rig(rescaled_mesh, base.skeleton.transformed(2, np.full(3, 5.0)), base.weights)
    too_low, unweighted = weights.copy(), weights.copy()
    too_low[10] *= 0.99
    unweighted[10] = 0.0
    nan_vertices = base.mesh.vertices.copy()
    nan_vertices[3] = np.nan
    broken_mesh = Mesh.from_arrays(nan_vertices, base.mesh.faces)
    samples = [
        Sample(base, None, "base"),
        Sample(rescaled, None, "rescaled copy"),
        Sample(pose_rig(base, np.random.default_rng(0)), None, "posed"),
        Sample(figure(arm=0.5), None, "shorter arms"),
        Sample(chain_on(base, 2), None, "one bone"),
        Sample(chain_on(base, 102), None, "101 bones"),
        Sample(chain_on(base, 101), None, "100 bones"),
        Sample(with_weights(other, scipy.sparse.csr_matrix(slightly_low)), None, "0.9995 row"),
        Sample(with_weights(base, scipy.sparse.csr_matrix(too_low)), None, "0.99 row"),
        Sample(with_weights(base, scipy.sparse.csr_matrix(unweighted)), None, "unweighted"),
        Sample(Rig(broken_mesh, base.skeleton, base.weights), None, "nan"),
    ]
    kept, report = curate(samples)
    assert [s.uuid for s in kept] == ["base", "posed", "shorter arms", "100 bones", "0.9995 row"]
    assert report.dropped == {
        "duplicate": ["rescaled copy (of base)"],
        "single bone": ["one bone"],
        "over 100 bones": ["101 bones"],
        "weights do not sum to 1": ["0.99 row"],
        "vertices without weights": ["unweighted"],
        "non-finite values": ["nan"],
    }
    assert report.renormalized == ["0.9995 row"]
    np.testing.assert_allclose(np.asarray(kept[-1].rig.weights.sum(axis=1)).ravel(), 1.0, atol=1e-12)


# The glTF rig reader.


@requires_shared
def test_gltf_rig_matches_its_rignet_conversion() -> None:
    rig = read_gltf_rig(RIGGED / "khronos_CesiumMan.glb")
    obj = load_mesh(RIGGED / "khronos_CesiumMan.obj")
    skeleton, weights = read_rignet(RIGGED / "khronos_CesiumMan_rig.txt", len(obj.vertices))
    assert set(rig.skeleton.names) == set(skeleton.names)
    order = [rig.skeleton.names.index(name) for name in skeleton.names]
    np.testing.assert_allclose(rig.skeleton.joints[order], skeleton.joints, atol=1e-5)
    parent_names = [rig.skeleton.names[p] if p >= 0 else None for p in rig.skeleton.parents[order]]
    assert parent_names == [skeleton.names[p] if p >= 0 else None for p in skeleton.parents]
    # The OBJ welds the GLB's seam vertices: compare each OBJ vertex with the GLB vertex at its place.
    distance, nearest = cKDTree(rig.mesh.vertices).query(obj.vertices)
    assert distance.max() < 1e-5
    np.testing.assert_allclose(rig.dense_weights()[nearest][:, order], weights.toarray(), atol=1e-5)


# The builder, loader and stats.


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """3 capsule figures (as an NPZ shard) and 3 training rigs, each with one posed copy."""
    source = tmp_path_factory.mktemp("source")
    figures = [figure(arm, leg) for arm, leg in ((0.6, 0.8), (0.4, 0.9), (0.7, 0.6))]
    samples = [Sample(rig, None, f"figure{i}", "figure") for i, rig in enumerate(figures)]
    write_articulation_npz(source / "figures.npz", samples)
    for name in TRAIN_RIGS:
        for suffix in (".obj", "_rig.txt"):
            (source / f"{name}{suffix}").symlink_to(TRAIN / f"{name}{suffix}")
    (source / "MANIFEST.tsv").symlink_to(TRAIN / "MANIFEST.tsv")
    out = tmp_path_factory.mktemp("built")
    build_dataset(out, [source], poses=1, shard_size=5, workers=1)
    return out


@pytest.mark.slow
@requires_shared
def test_built_samples_are_valid_rigs_in_the_frame_of_their_points(built: Path) -> None:
    dataset = list(iter_samples(built))
    assert len(dataset) == 12
    uuids = {sample.uuid for sample in dataset}
    assert {"figure0", "figure0_pose1", "assimp_dwarf", "bw_rat_pose1"} <= uuids
    for sample in dataset:
        skeleton = sample.rig.skeleton
        Skeleton(skeleton.joints, skeleton.parents, skeleton.names)
        np.testing.assert_allclose(np.asarray(sample.rig.weights.sum(axis=1)).ravel(), 1.0, atol=1e-6)
        assert sample.points.shape == (8192, 6)
        np.testing.assert_allclose(np.linalg.norm(sample.points[:, 3:], axis=1), 1.0, atol=2e-3)
        vertices = sample.rig.mesh.vertices
        assert np.abs(vertices).max() <= 0.5
        surface = trimesh.sample.sample_surface(sample.rig.mesh.to_trimesh(), 50_000, seed=0)[0]
        # The remesh the points come from lies about one voxel (1/128) outside the mesh.
        assert cKDTree(surface).query(sample.points[:, :3])[0].max() < 0.03, sample.uuid
    for sample in list(dataset)[::3]:
        # Already in its points' cube, a mesh is mapped by the identity; in a cube fitted to the
        # mesh itself (the released code's frame mix-up), by a scale of about 0.985.
        _, cube = prepare_points(sample.rig.mesh.vertices, sample.rig.mesh.faces)
        assert np.abs(cube.center).max() < 2e-4 and abs(cube.scale - 1) < 2e-3, sample.uuid


@pytest.mark.slow
@requires_shared
def test_build_records_categories_and_poses(built: Path) -> None:
    by_uuid = {sample.uuid: sample for sample in list(iter_samples(built))}
    assert by_uuid["figure1_pose1"].category == "figure"
    assert by_uuid["assimp_dwarf"].category == "humanoid"
    assert by_uuid["bw_Wolf_dae_pose1"].category == "quadruped"
    original, posed = by_uuid["bw_rat"].rig, by_uuid["bw_rat_pose1"].rig
    # The joints moved into the unit cube by the very map that moved the vertices.
    source = load_mesh(TRAIN / "bw_rat.obj").vertices
    skeleton, _ = read_rignet(TRAIN / "bw_rat_rig.txt")
    scale = np.ptp(original.mesh.vertices, axis=0).max() / np.ptp(source, axis=0).max()
    offset = original.mesh.vertices[0] - scale * source[0]
    np.testing.assert_allclose(original.mesh.vertices, source * scale + offset, atol=1e-9)
    np.testing.assert_allclose(original.skeleton.joints, skeleton.joints * scale + offset, atol=1e-9)
    assert not np.allclose(original.mesh.vertices, posed.mesh.vertices, atol=1e-3)
    assert (original.weights != posed.weights).nnz == 0
    report = json.loads((built / "build_report.json").read_text())
    assert (report["rigs_kept"], report["samples"], report["posed_samples"], report["shards"]) == (6, 12, 6, 3)
    assert report["failed"] == {} and report["dropped"] == {}


@pytest.mark.slow
@requires_shared
def test_stats_prints_the_counts_and_draws_the_histogram(built: Path, tmp_path: Path) -> None:
    png = tmp_path / "bones.png"
    result = subprocess.run(
        [sys.executable, "-m", "rigcli.cli.data", "stats", str(built), "--histogram", str(png)],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    lines = [line.split() for line in result.stdout.splitlines()]
    assert ["12", "samples"] in lines
    assert ["figure", "6", "50.0%"] in lines
    bones = [len(sample.rig.skeleton) - 1 for sample in list(iter_samples(built))]
    for first, last, count in histogram(np.array(bones)):
        row = next(line for line in lines if line[:1] == [f"{first}-{last}"])
        assert row[1] == str(count)
    assert PIL.Image.open(png).size[0] > 100


def test_histogram_bins_of_ten() -> None:
    assert histogram(np.array([2, 10, 11, 35])) == [(1, 10, 2), (11, 20, 1), (21, 30, 0), (31, 40, 1)]


@pytest.mark.slow
@requires_shared
def test_the_test_set_is_refused(tmp_path: Path) -> None:
    command = ["build", "--out", str(tmp_path / "out"), "--from", str(RIGGED)]
    result = subprocess.run(
        [sys.executable, "-m", "rigcli.cli.data", *command], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 1 and "test set" in result.stderr and "Traceback" not in result.stderr
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "fox.glb").symlink_to(RIGGED / "khronos_Fox.glb")
    with pytest.raises(RigcliError, match="test set"):
        build_dataset(tmp_path / "out", [linked], workers=1)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_generated_samples_are_built_with_their_family(tmp_path: Path) -> None:
    report = build_dataset(tmp_path, [], synth=2, seed=11, poses=3, workers=1)
    samples = list(iter_samples(tmp_path))
    assert report["failed"] == {} and report["posed_samples"] == 0
    assert report["samples"] == len(samples) == 2 - sum(report["dropped"].values())
    assert all(sample.category not in ("", "unknown") for sample in samples)


def test_validation_holds_out_whole_models_with_their_posed_copies() -> None:
    names = [f"model_{i}" for i in range(2000)]
    held = [n for n in names if is_held_out(n, 8)]
    assert 0.05 < len(held) / len(names) < 0.11
    for name in names:
        assert all(is_held_out(f"{name}_pose{k}", 8) == is_held_out(name, 8) for k in (1, 2, 4))
    # Only a pose suffix ties ids together: other suffixes are models of their own.
    assert {is_held_out(f"{n}_dae", 8) for n in held} == {True, False}


def test_a_build_keeps_only_the_rigs_of_the_licences_named(tmp_path: Path) -> None:
    licences = {"cc0_man": "CC0-1.0 (Quaternius License.txt)", "sa_wolf": "CC-BY-SA-4.0 (nssm README)",
                "by_fox": "CC-BY-3.0 (YoFrankie!)", "gpl_rat": "GPL-2.0-or-later (demo-models)",
                "unstated_cow": "not stated (no licence file)", "figure0": "MIT (repo LICENSE)", "figure1": "GPL-3.0"}
    rows = "".join(f"{name}\t{licence}\tanimal\n" for name, licence in licences.items())
    (tmp_path / "MANIFEST.tsv").write_text(f"name\tlicense\tcategory\n{rows}", encoding="utf-8")
    for name in ("cc0_man", "sa_wolf", "gpl_rat", "unstated_cow", "unlisted_cat"):
        (tmp_path / f"{name}.obj").touch()
        (tmp_path / f"{name}_rig.txt").touch()
    (tmp_path / "by_fox.glb").touch()
    write_articulation_npz(tmp_path / "figures.npz", [Sample(figure(), None, f"figure{i}", "figure") for i in range(2)])

    jobs, skipped = find_jobs(tmp_path, frozenset({"CC0", "CC-BY", "MIT"}))
    assert sorted(Path(job.name).name for job in jobs) == ["by_fox.glb", "cc0_man_rig.txt", "figures.npz"]
    assert skipped[str(tmp_path / "sa_wolf_rig.txt")] == "licence CC-BY-SA is not among --licenses"
    assert "not stated" in skipped[str(tmp_path / "unstated_cow_rig.txt")]
    assert str(tmp_path / "unlisted_cat_rig.txt") in skipped and str(tmp_path / "gpl_rat_rig.txt") in skipped
    shard = next(job for job in jobs if job.name.endswith(".npz"))
    assert [source.uuid for source in shard.load()] == ["figure0"]
    assert len(find_jobs(tmp_path)[0]) == 7  # without --licenses, every rig
    assert [licence_family(t) for t in ("CC0-1.0 for media", "AGPL-3.0-or-later (Ruth2)", "MIT", "free to use")] == [
        "CC0", "AGPL", "MIT", None]

    result = CliRunner().invoke(data_command, ["build", "--out", str(tmp_path / "out"), "--from", str(tmp_path),
                                               "--licenses", " , "])
    assert result.exit_code == 2 and "at least one licence" in result.output
