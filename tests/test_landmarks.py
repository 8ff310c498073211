"""The landmark finder and the Mixamo template it places: its numpy forward pass, the artists' names
it learns from, sides, and the template skeleton on real humanoids."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import torch
import trimesh
from click.testing import CliRunner

from conftest import RIGGED, SHARED, TRAIN, requires_shared
from test_motion import HUMANOIDS, assert_walks_sanely
from rigcli.cli.train import command as train_command
from rigcli.data.synth.body import Box, Capsule, body_mesh
from rigcli.data.synth.draft import VOXELS_ACROSS, Draft, finish
from rigcli.data.synth.humanoid import sample_humanoid
from rigcli.errors import RigcliError
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import landmarks_path
from rigcli.pipeline import Rigger
from rigcli.preprocess.prepared import Prepared
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.examples import TURNS, RigExample
from rigcli.skeleton.frames import from_paper_frame, vertical_turns
from rigcli.skeleton.landmarks import (LANDMARKS, PAIRS, LandmarkConfig, LandmarkFinder, load_landmark_finder, matched_pairs,
                                      mirrored_pairs, sided)
from rigcli.skeleton.names import SIDES, humanoid_roles
from rigcli.skeleton.landmark_surface import (MOVED, ROLES as MOVED_ROLES, SurfaceConfig, SurfaceRefiner, ball, body_axes,
                                              mesh_frame_points)
from rigcli.skeleton.template import FINGERS, ROLES, finger_chains, finger_names, mixamo_skeleton, with_extra_parts
from rigcli.skeleton.train_landmark_surface import SurfaceHead, body_of, make_batch as make_surface_batch
from rigcli.skeleton.train_landmarks import (SWAPPED, LandmarkHead, artist_landmark_joints, landmark_distances,
                                           landmark_joints, make_batch, shape_landmark_joints)

# Mixamo's skeleton without fingers, as its rigs name and join it.
MIXAMO = tuple("mixamorig:" + name for name in (
    "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "HeadTop_End",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToe_End",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToe_End"))
MIXAMO_PARENTS = [-1, 0, 1, 2, 3, 4, 5, 3, 7, 8, 9, 3, 11, 12, 13, 0, 15, 16, 17, 18, 0, 20, 21, 22, 23]


def test_rig_runs_the_landmark_head_in_numpy_as_torch_runs_it() -> None:
    config = LandmarkConfig(width=32, hidden=16)
    torch.manual_seed(0)
    head = LandmarkHead(config).eval()
    hidden = np.random.default_rng(0).normal(size=(9, 32)).astype(np.float32)
    joints = np.random.default_rng(1).normal(size=(9, 3))
    mask = torch.ones(1, 9, dtype=torch.bool)
    with torch.no_grad():
        positions, logit = head(torch.as_tensor(hidden)[None], torch.as_tensor(joints, dtype=torch.float32)[None], mask)
    finder = LandmarkFinder(config, [{name: tensor.numpy() for name, tensor in head.state_dict().items()}])
    np.testing.assert_allclose(finder.positions(hidden, joints), positions[0].numpy(), atol=1e-5)
    assert abs(finder.humanoid(hidden) - torch.sigmoid(logit[0]).item()) < 1e-5



def test_export_writes_landmark_heads_as_one_file_averaging_their_landmarks_side_with_side_and_likelihoods(tmp_path: Path) -> None:
    config = LandmarkConfig(width=32, hidden=16)
    hidden = np.random.default_rng(0).normal(size=(9, 32)).astype(np.float32)
    joints = np.random.default_rng(1).normal(size=(9, 3))
    runs, found, likelihoods = [], [], []
    for seed in (0, 1):
        torch.manual_seed(seed)
        head = LandmarkHead(config).eval()
        with torch.no_grad():
            positions, logit = head(torch.as_tensor(hidden)[None], torch.as_tensor(joints, dtype=torch.float32)[None],
                                    torch.ones(1, 9, dtype=torch.bool))
        runs.append(tmp_path / f"seed{seed}.pt")
        torch.save({"model": head.state_dict(), "optimizer": {}, "model_config": {"kind": "landmarks", **config.to_dict()},
                    "step": 3}, runs[-1])
        found.append(positions[0].numpy())
        likelihoods.append(torch.sigmoid(logit[0]).item())
    result = CliRunner().invoke(train_command, ["export", *map(str, runs), str(tmp_path / "two.pt")])
    assert result.exit_code == 0, result.output
    finder = load_landmark_finder(tmp_path / "two.pt")
    assert finder.config.members == 2
    np.testing.assert_allclose(finder.positions(hidden, joints), (found[0] + matched_pairs(found[1], found[0])) / 2, atol=1e-5)
    assert finder.humanoid(hidden) == pytest.approx(np.mean(likelihoods), abs=1e-5)

    result = CliRunner().invoke(train_command, ["export", str(tmp_path / "two.pt"), str(runs[0]), str(tmp_path / "three.pt")])
    assert isinstance(result.exception, RigcliError) and "one-head landmark checkpoints" in str(result.exception)
    assert not (tmp_path / "three.pt").exists()


@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_a_humanoids_landmarks_turn_with_it_through_the_turns_the_selector_reads_it_at() -> None:
    rigger = Rigger(template="mixamo")
    hidden, curve, _ = rigger.turned_states(Prepared(load_mesh(RIGGED / "quaternius_Male_Casual.obj")), rigger.template_turns)
    finder = rigger.landmark_finder
    turn = vertical_turns(len(hidden))[1]
    turned = np.roll(hidden, -1, axis=0)  # the body read from its next turn on: turned by `turn`
    found = finder.positions_over_turns(hidden, curve.joints)
    found_turned = finder.positions_over_turns(turned, curve.joints @ turn.T) @ turn
    np.testing.assert_allclose(matched_pairs(found_turned, found), found, atol=1e-5)
    assert finder.humanoid_over_turns(turned) == pytest.approx(finder.humanoid_over_turns(hidden))


def test_a_pair_counts_in_its_nearer_order_and_gets_its_sides_from_x() -> None:
    target = torch.zeros(1, len(LANDMARKS), 3)
    target[0, PAIRS[:, 0], 0], target[0, PAIRS[:, 1], 0] = 1.0, -1.0  # left at +X
    found = target.clone()
    found[0, PAIRS[0].tolist()] = found[0, PAIRS[0, ::-1].tolist()]  # the shoulders the other way round
    known = torch.ones(1, len(LANDMARKS), dtype=torch.bool)
    assert landmark_distances(found, target, known, torch.ones(1)).abs().max() == 0
    placed = dict(zip(LANDMARKS, sided(found[0].numpy())))
    assert placed["LeftShoulder"][0] == 1.0 and placed["RightShoulder"][0] == -1.0


def test_mirrored_pairs_are_mirror_images_about_their_middle() -> None:
    landmarks = np.random.default_rng(0).normal(size=(len(LANDMARKS), 3))
    landmarks[PAIRS[:, 0], 0] += 3  # the pairs apart along X, as on a humanoid facing +Z
    landmarks[PAIRS[:, 1], 0] -= 3
    mirrored = mirrored_pairs(landmarks)
    left, right = mirrored[PAIRS[:, 0]], mirrored[PAIRS[:, 1]]
    middle = landmarks[PAIRS, 0].mean()
    np.testing.assert_allclose(left[:, 0] - middle, middle - right[:, 0])
    np.testing.assert_allclose(left[:, 1:], right[:, 1:])
    np.testing.assert_allclose(left[:, 1:], landmarks[PAIRS, 1:].mean(axis=1))  # each pair's height and depth kept
    np.testing.assert_allclose(left[:, 0] - right[:, 0], landmarks[PAIRS[:, 0], 0] - landmarks[PAIRS[:, 1], 0])
    np.testing.assert_array_equal(mirrored[: PAIRS.min()], landmarks[: PAIRS.min()])



def test_half_a_batch_is_humanoids_with_landmarks_as_many_the_artists_as_procedural_however_few_the_artists() -> None:
    def example(name: str, kind: float) -> RigExample:  # `kind` rides in per_diagonal, to tell the drawn apart
        return RigExample(np.zeros((TURNS, 3, 8), np.float32), np.zeros((TURNS, 3, 3), np.float32),
                          np.zeros((TURNS, 1, 3), np.float32), np.array([-1]), ("hips",), 0, kind, name)

    examples = [example("artist_human", 1.0)] + [example(f"synth_humanoid_{i}", 2.0) for i in range(9)]
    examples.append(example("artist_fox", 3.0))
    joints = [np.zeros(len(LANDMARKS), int)] * 10 + [None]
    kinds = make_batch(examples, joints, {e.name for e in examples[:10]})(torch.Generator().manual_seed(0), 4000)[4]
    assert (kinds[:1000] == 1.0).all() and (kinds[1000:2000] == 2.0).all()
    assert 0.05 < (kinds[2000:] == 3.0).float().mean() < 0.13  # the other half any of the 11 rigs

def test_the_artists_names_give_the_landmarks_and_the_chest_is_the_highest_spine_joint() -> None:
    names = ("pelvis", "spine_01", "spine_02", "neck_01", "head", "thigh_l", "calf_l", "foot_l", "thigh_r", "calf_r",
             "foot_r", "clavicle_l", "upperarm_l", "lowerarm_l", "hand_l", "clavicle_r", "upperarm_r", "lowerarm_r", "hand_r")
    parents = np.array([-1, 0, 1, 2, 3, 0, 5, 6, 0, 8, 9, 2, 11, 12, 13, 2, 15, 16, 17])
    joints = dict(zip(LANDMARKS, landmark_joints(Skeleton(np.zeros((len(names), 3)), parents, names))))
    assert joints["Hips"] == 0 and joints["Spine2"] == 2 and joints["Neck"] == 3 and joints["Head"] == 4
    assert joints["LeftHand"] == 14 and joints["RightForeArm"] == 17 and joints["LeftShoulder"] == 11
    assert joints["LeftToeBase"] == -1
    assert landmark_joints(Skeleton(np.zeros((3, 3)), np.array([-1, 0, 1]), ("root", "a", "b"))) is None



@requires_shared
def test_the_hips_are_the_joint_the_legs_and_the_spine_hang_from() -> None:
    truth, _ = read_rignet(RIGGED / "quaternius_Male_Casual_rig.txt")  # its Hips is the spine's start, under Body
    hips = truth.names[landmark_joints(truth)[LANDMARKS.index("Hips")]]
    assert hips == "Body" and "Hips" in truth.names
    # A humanoid whose legs hang from a control on the ground, below its knees, keeps the hips its names give.
    names = ("Root", "Hips", "Spine", "Head", "UpLeg.L", "Leg.L", "Foot.L", "UpLeg.R", "Leg.R", "Foot.R",
             "Arm.L", "ForeArm.L", "Hand.L", "Arm.R", "ForeArm.R", "Hand.R")
    parents = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 2, 10, 11, 2, 13, 14])
    joints = np.array([[0, 0, 0], [0, 1.0, 0], [0, 1.3, 0], [0, 1.7, 0], [0.1, 1.05, 0], [0.1, 0.55, 0], [0.1, 0.1, 0],
                       [-0.1, 1.05, 0], [-0.1, 0.55, 0], [-0.1, 0.1, 0], [0.2, 1.4, 0], [0.5, 1.4, 0], [0.8, 1.4, 0],
                       [-0.2, 1.4, 0], [-0.5, 1.4, 0], [-0.8, 1.4, 0]])
    assert landmark_joints(Skeleton(joints, parents, names))[LANDMARKS.index("Hips")] == 1
    joints[0, 1] = 1.1  # now above the knees: the joint both legs and the spine hang from
    assert landmark_joints(Skeleton(joints, parents, names))[LANDMARKS.index("Hips")] == 0


def test_a_humanoid_whose_names_do_not_map_has_the_same_landmarks_from_its_shape() -> None:
    skeleton = sample_humanoid(np.random.default_rng(2)).skeleton
    by_names = landmark_joints(skeleton)
    assert by_names is not None and (by_names >= 0).sum() >= 15
    assert landmark_joints(Skeleton(skeleton.joints, skeleton.parents, tuple(f"bone{j}" for j in range(len(skeleton.names))))) is None
    np.testing.assert_array_equal(shape_landmark_joints(skeleton.joints, skeleton.parents), by_names)
    chain = np.array([[0, y, 0] for y in range(5)], float)
    assert shape_landmark_joints(chain, np.array([-1, 0, 1, 2, 3])) is None


def test_rig_runs_the_surface_stage_in_numpy_as_torch_runs_it() -> None:
    config = SurfaceConfig(width=16, count=8)
    torch.manual_seed(0)
    head = SurfaceHead(config).eval()
    refiner = SurfaceRefiner(config, {name: tensor.numpy() for name, tensor in head.state_dict().items()})
    rng = np.random.default_rng(0)
    for role, sizes in ((0, (5, 8)), (len(MOVED_ROLES) - 1, (0, 3))):  # a near ball with no points in it pools zeros
        balls = [rng.normal(size=(size, 6)).astype(np.float32) for size in sizes]
        points, mask = np.zeros((1, 2, 8, 6), np.float32), np.zeros((1, 2, 8), bool)
        for i, found in enumerate(balls):
            points[0, i, : len(found)], mask[0, i, : len(found)] = found, True
        with torch.no_grad():
            moved = head(torch.as_tensor(points), torch.as_tensor(mask), torch.tensor([role]), torch.tensor([0.4]))
        np.testing.assert_allclose(refiner.step(balls, role, 0.4), moved[0].numpy(), atol=1e-5)


def test_the_body_axes_are_its_left_up_and_where_its_toes_point() -> None:
    landmarks = np.zeros((len(LANDMARKS), 3))
    landmarks[PAIRS[:, 0], 0], landmarks[PAIRS[:, 1], 0] = 1.0, -1.0  # left at +X
    for side in SIDES:
        landmarks[LANDMARKS.index(side + "ToeBase"), 2] = 0.3  # toes ahead of the ankles, along +Z
    np.testing.assert_allclose(body_axes(landmarks), np.eye(3), atol=1e-12)
    turn = np.array([[0.8, 0.0, 0.6], [0.0, 1.0, 0.0], [-0.6, 0.0, 0.8]])  # about +Y
    np.testing.assert_allclose(body_axes(landmarks @ turn.T), turn.T, atol=1e-12)  # rows: the turned axes
    landmarks[[LANDMARKS.index(side + "ToeBase") for side in SIDES], 2] = -0.3
    np.testing.assert_allclose(body_axes(landmarks)[2], [0, 0, -1], atol=1e-12)


def test_a_ball_is_the_points_within_its_radius_along_its_axes_at_most_count_of_them() -> None:
    points = np.zeros((5, 6), np.float32)
    points[:, 0] = [1.0, 1.1, 1.45, 2.0, 0.0]
    points[:, 3] = 1.0  # normals along +X
    mirrored = np.diag([-1.0, 1.0, 1.0])
    found = ball(points, np.array([1.0, 0.0, 0.0]), mirrored, 0.5, 10, np.random.default_rng(0))
    np.testing.assert_allclose(np.sort(found[:, 0]), [-0.9, -0.2, 0.0], atol=1e-6)  # over the radius, mirrored
    np.testing.assert_allclose(found[:, 3], -1.0)
    assert len(ball(points, np.array([1.0, 0.0, 0.0]), np.eye(3), 0.5, 2, np.random.default_rng(0))) == 2


def test_a_batchs_target_moves_each_start_onto_its_joint_along_the_axes_it_is_read_along() -> None:
    rng = np.random.default_rng(2)
    draft = sample_humanoid(rng)
    rig = finish(draft, rng, 2, upright=1.0).rig
    body = body_of(rig.mesh, rig.skeleton, "synth_humanoid_2", True, 512)
    config = SurfaceConfig(points=512, count=16)
    points, mask, role, level, procedural, target = make_surface_batch([body], config)(torch.Generator().manual_seed(0), 64)
    assert points.shape == (64, 2, 16, 6) and mask[:, 1].sum(dim=1).min() > 0 and (procedural == 1).all()
    assert (points[mask][:, :3].norm(dim=-1) < 1).all()
    height = np.ptp(body.points[:, 1])
    assert 0.005 < float(target.norm(dim=-1).mean()) * config.near < 2 * 0.05 * np.sqrt(3)  # a few % of the height off
    assert set(role.tolist()) == set(range(len(MOVED_ROLES)))
    assert ((level > -0.2) & (level < 1.2)).all() and height > 0


def test_export_puts_a_surface_stage_after_the_landmark_heads(tmp_path: Path) -> None:
    torch.manual_seed(0)
    head, surface = LandmarkHead(LandmarkConfig(width=32, hidden=16)), SurfaceHead(SurfaceConfig(width=16, count=8))
    torch.save({"model": head.state_dict(), "model_config": {"kind": "landmarks", **head.config.to_dict()}, "step": 3},
               tmp_path / "heads.pt")
    torch.save({"model": surface.state_dict(), "model_config": {"kind": "landmark_surface", **surface.config.to_dict()},
                "step": 5}, tmp_path / "surface.pt")
    result = CliRunner().invoke(train_command, ["export", str(tmp_path / "heads.pt"), "--surface", str(tmp_path / "surface.pt"),
                                                str(tmp_path / "both.pt")])
    assert result.exit_code == 0, result.output
    finder = load_landmark_finder(tmp_path / "both.pt")
    assert finder.config.members == 1 and finder.surface.config == surface.config
    np.testing.assert_array_equal(finder.surface.weights["out.2.bias"], surface.state_dict()["out.2.bias"].numpy())
    assert load_landmark_finder(tmp_path / "heads.pt").surface is None
    result = CliRunner().invoke(train_command, ["export", str(tmp_path / "surface.pt"), "--surface", str(tmp_path / "surface.pt"),
                                                str(tmp_path / "wrong.pt")])
    assert isinstance(result.exception, RigcliError) and not (tmp_path / "wrong.pt").exists()


@requires_shared
@pytest.mark.slow
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_the_surface_stage_brings_each_rigged_humanoids_landmarks_nearer_the_artists() -> None:
    rigger = Rigger(template="mixamo")
    finder = rigger.landmark_finder
    assert finder.surface is not None
    for name in HUMANOIDS:
        prepared = Prepared(load_mesh(RIGGED / f"{name}.obj"))
        hidden, curve, cube = rigger.turned_states(prepared, rigger.template_turns)
        first = sided(cube.invert(from_paper_frame(finder.positions_over_turns(hidden, curve.joints))))
        cloud, _ = prepared.points(rigger.joint_selector.config.points, rigger.seed)
        moved = finder.surface.refined(first, mesh_frame_points(cloud, cube, finder.surface.config.points))
        truth, _ = read_rignet(RIGGED / f"{name}_rig.txt", len(prepared.mesh.vertices))
        joints = artist_landmark_joints(truth)
        if np.subtract(*truth.joints[joints[[LANDMARKS.index(side + "UpLeg") for side in SIDES]], 0]) < 0:
            joints = joints[SWAPPED]  # its Left is the viewer's
        known = [landmark for landmark, _, _ in MOVED if joints[landmark] >= 0]
        artist = truth.joints[joints[known]]
        before = np.linalg.norm(first[known] - artist, axis=1).mean()
        after = np.linalg.norm(moved[known] - artist, axis=1).mean()
        assert after < 0.95 * before, name


def test_the_template_is_mixamos_hierarchy_and_reaches_the_top_of_the_head_and_the_toes() -> None:
    landmarks = {"Hips": [0, 1.0, 0], "Spine2": [0, 1.4, 0], "Neck": [0, 1.5, 0], "Head": [0, 1.6, 0]}
    for side, sign in SIDES.items():
        arm = [[0.05, 1.45, 0], [0.15, 1.45, 0], [0.4, 1.45, 0], [0.65, 1.45, 0]]
        leg = [[0.1, 0.95, 0], [0.1, 0.5, 0], [0.1, 0.1, 0], [0.1, 0.02, 0.1]]
        for part, at in zip(("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase"), arm + leg):
            landmarks[side + part] = np.array([sign * at[0], at[1], at[2]])
    landmarks = {role: np.asarray(at, float) for role, at in landmarks.items()}
    vertices = np.array([[0, 1.75, 0], [0.1, 0.0, 0.18], [-0.1, 0.0, 0.18], [0.6, 2.0, 0], [-0.7, 1.45, -0.1]])
    skeleton = mixamo_skeleton(landmarks, vertices)
    assert skeleton.names == MIXAMO and list(skeleton.parents) == MIXAMO_PARENTS
    at = dict(zip(ROLES, skeleton.joints))
    assert np.allclose(at["HeadTop_End"], [0, 1.75, 0])  # not the raised hand's vertex beside it
    assert np.allclose(at["LeftToe_End"], [0.1, 0.02, 0.18]) and np.allclose(at["Spine1"], [0, 1.0 + 0.8 / 3, 0])
    assert humanoid_roles(skeleton.joints, skeleton.parents) is not None
    landmarks["LeftFoot"] = np.array([0.1, -0.05, 0])
    assert mixamo_skeleton(landmarks, vertices).joints[ROLES.index("LeftFoot"), 1] == 0  # not below the ground


@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
@pytest.mark.parametrize("name", ["khronos_CesiumMan", "quaternius_Female_Casual"])
def test_the_template_on_a_real_humanoid_is_mixamos_skeleton_with_its_left_at_plus_x(name: str) -> None:
    mesh = load_mesh(RIGGED / f"{name}.obj")
    skeleton = Rigger(template="mixamo").skeleton(mesh)
    assert skeleton.names == MIXAMO and list(skeleton.parents) == MIXAMO_PARENTS
    at = dict(zip(ROLES, skeleton.joints))
    height = float(np.ptp(mesh.vertices[:, 1]))
    assert at["LeftHand"][0] > at["Hips"][0] > at["RightHand"][0]
    assert at["Head"][1] > at["Spine2"][1] > at["Hips"][1] > at["LeftLeg"][1] > at["LeftFoot"][1]
    assert at["HeadTop_End"][1] <= mesh.vertices[:, 1].max() + 1e-9 and at["HeadTop_End"][1] > at["Head"][1]
    assert abs(at["LeftUpLeg"][1] - at["RightUpLeg"][1]) < 0.05 * height


def test_a_humanoid_standing_sideways_is_mirrored_across_z_with_its_left_where_it_faces() -> None:
    landmarks = np.random.default_rng(0).normal(size=(len(LANDMARKS), 3)) * 0.1
    landmarks[PAIRS[:, 0], 2] += 1  # the pairs apart along Z
    landmarks[PAIRS[:, 1], 2] -= 1
    toes = [LANDMARKS.index(side + "ToeBase") for side in SIDES]
    for facing in (1, -1):
        landmarks[toes, 0] = facing  # the toes ahead of the ankles, along +X or -X
        placed = dict(zip(LANDMARKS, mirrored_pairs(sided(landmarks))))
        assert placed["LeftHand"][2] == pytest.approx(-placed["RightHand"][2], abs=0.3)
        assert -facing * placed["LeftHand"][2] > 0 and placed["LeftHand"][0] == placed["RightHand"][0]


@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_a_humanoid_modelled_facing_x_has_its_hands_where_the_artists_are() -> None:
    mesh = load_mesh(TRAIN / "quaternius_Animated_Human.obj")  # held out from training; faces +X, arms along Z
    truth, _ = read_rignet(TRAIN / "quaternius_Animated_Human_rig.txt", len(mesh.vertices))
    artist = dict(zip(LANDMARKS, truth.joints[landmark_joints(truth)]))
    at = dict(zip(ROLES, Rigger(template="mixamo").skeleton(mesh).joints))
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    for hand in ("LeftHand", "RightHand"):
        assert np.linalg.norm(at[hand] - artist[hand]) < 0.06 * diagonal


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_the_classifier_finds_each_rigged_humanoid_and_takes_no_other_model_for_one() -> None:
    rigger = Rigger(template="auto")
    finder = rigger.landmark_finder
    with open(RIGGED / "MANIFEST.tsv", newline="") as manifest:
        categories = {row["name"]: row["category"] for row in csv.DictReader(manifest, delimiter="\t")}
    for name, category in categories.items():
        if name == "quaternius_Avocado":  # an avocado with arms and legs, on Mixamo's skeleton: taken for a humanoid
            continue
        states = rigger.turned_states(Prepared(rigger.upright(load_mesh(RIGGED / f"{name}.obj"))), rigger.template_turns)
        likelihood = finder.humanoid_over_turns(states[0])
        assert (likelihood >= finder.config.threshold) == (category == "humanoid"), (name, likelihood)


@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_auto_takes_a_humanoid_for_one_and_a_fox_for_none() -> None:
    assert Rigger(template="auto").skeleton(load_mesh(RIGGED / "quaternius_Male_Casual.obj")).names == MIXAMO
    assert Rigger(template="auto").skeleton(load_mesh(RIGGED / "khronos_Fox.obj")).names[0] != MIXAMO[0]


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_rig_template_mixamo_with_the_walk_writes_a_glb_whose_clip_moves_mixamos_joints(tmp_path: Path) -> None:
    out = tmp_path / "man.glb"
    result = subprocess.run([sys.executable, "-m", "rigcli.cli.rig", str(RIGGED / "khronos_CesiumMan.obj"),
                             "--template", "mixamo", "--motion", str(SHARED / "data" / "motion" / "cmu_131_01_walk.bvh"),
                             "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    gltf = pygltflib.GLTF2().load(str(out))
    (animation,) = gltf.animations
    moved = {gltf.nodes[channel.target.node].name for channel in animation.channels}
    assert {"mixamorig:Hips", "mixamorig:LeftForeArm", "mixamorig:RightLeg", "mixamorig:Spine1"} <= moved
    assert {node.name for node in gltf.nodes} >= set(MIXAMO)


@requires_shared
def test_a_given_skeleton_and_a_template_together_are_a_usage_error(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "rigcli.cli.rig", str(RIGGED / "khronos_CesiumMan.obj"),
                             "--skeleton", str(RIGGED / "khronos_CesiumMan_rig.txt"), "--template", "mixamo",
                             "-o", str(tmp_path / "man.glb")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "--template" in result.stderr and not list(tmp_path.iterdir())


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_rig_batch_template_mixamo_gives_each_humanoid_mixamos_skeleton(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    shutil.copy(RIGGED / "khronos_CesiumMan.obj", tmp_path / "in" / "man.obj")
    result = subprocess.run([sys.executable, "-m", "rigcli.cli.batch", str(tmp_path / "in"), "-o", str(tmp_path / "out"),
                             "--template", "mixamo", "--workers", "1"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    gltf = pygltflib.GLTF2().load(str(tmp_path / "out" / "man.glb"))
    assert sorted(gltf.nodes[j].name for j in gltf.skins[0].joints) == sorted(MIXAMO)


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
@pytest.mark.parametrize("name", HUMANOIDS)
def test_the_walk_on_each_humanoids_template_keeps_legs_under_hips_moves_no_vertex_far_and_goes_forward(name) -> None:
    # The template's hips sit nearer the line of its thighs than these artists' do, so the knee the
    # capture lifts to the hips' height rises a little above them.
    assert_walks_sanely(Rigger(template="mixamo").rig(load_mesh(RIGGED / f"{name}.obj")), knee_rise=0.04)


def test_a_part_the_template_does_not_reach_hangs_below_the_joint_nearest_where_it_grows() -> None:
    template = Skeleton(np.array([[0, 1.0, 0], [0, 2.0, 0]]), np.array([-1, 0]), ("mixamorig:Hips", "mixamorig:Head"))
    # A generated spine beside the template's, and a tail from its hips back and down.
    generated = Skeleton(np.array([[0, 1.02, 0], [0, 1.98, 0], [0, 0.9, -0.5], [0, 0.7, -1.0]]),
                         np.array([-1, 0, 0, 2]), ("a", "b", "tail1", "tail2"))
    skeleton = with_extra_parts(template, generated, reach=0.2)
    assert skeleton.names == ("mixamorig:Hips", "mixamorig:Head", "mixamorig:Hips_Extra1_1", "mixamorig:Hips_Extra1_2")
    assert list(skeleton.parents) == [-1, 0, 0, 2]
    assert with_extra_parts(template, generated, reach=2.0).names == template.names


@pytest.mark.slow
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_a_tailed_humanoids_template_is_mixamos_skeleton_with_the_tail_as_an_extra_chain() -> None:
    draft, mesh = procedural_humanoid(11)  # in the T pose, with a tail
    assert "tail" in draft.tags
    skeleton = Rigger(template="mixamo").skeleton(mesh)
    assert skeleton.names[: len(MIXAMO)] == MIXAMO and list(skeleton.parents[: len(MIXAMO)]) == MIXAMO_PARENTS
    extra = skeleton.names[len(MIXAMO):]
    assert extra and all(skeleton.names[parent] in MIXAMO or skeleton.names[parent] in extra
                         for parent in skeleton.parents[len(MIXAMO):])
    tail = [name for name in extra if name.startswith(("mixamorig:Hips_", "mixamorig:Spine_", "mixamorig:RightUpLeg_",
                                                      "mixamorig:LeftUpLeg_"))]
    assert len(tail) >= 2  # the tail leaves the body by the hips


def procedural_humanoid(seed: int) -> tuple[Draft, Mesh]:
    """The procedural humanoid of `seed` and its mesh, facing +Z."""
    draft = sample_humanoid(np.random.default_rng(seed))
    lows, highs = zip(*(shape.bounds() for shape in draft.shapes))
    extent = float((np.max(highs, axis=0) - np.min(lows, axis=0)).max())
    return draft, Mesh.from_arrays(*body_mesh(draft.shapes, voxel=extent / VOXELS_ACROSS, blend=draft.blend))


def hand_mesh(fingers: bool) -> tuple[np.ndarray, np.ndarray]:
    """A forearm along +X to a wrist at (1, 0, 0), a palm, a thumb forward (+Z) near the wrist, and
    four fingers apart, or one mitten."""
    shapes = [Capsule(0, np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), 0.1, 0.08),
              Box(0, np.array([1.12, 0, 0]), np.array([0.12, 0.04, 0.16]), np.eye(3), 0.02),
              Capsule(0, np.array([1.05, 0, 0.15]), np.array([1.15, 0, 0.35]), 0.035, 0.03)]
    if fingers:
        shapes += [Capsule(0, np.array([1.2, 0, z]), np.array([1.45, 0, z]), 0.03, 0.025) for z in (0.12, 0.04, -0.04, -0.12)]
    else:
        shapes.append(Box(0, np.array([1.32, 0, 0]), np.array([0.12, 0.035, 0.15]), np.eye(3), 0.03))
    return body_mesh(shapes, voxel=0.012, blend=0.005)


def test_separable_fingers_are_four_joints_from_knuckle_to_tip_thumb_first_then_across_the_palm() -> None:
    wrist, elbow = np.array([1.0, 0, 0]), np.array([0.0, 0, 0])
    chains = finger_chains(wrist, elbow, *hand_mesh(fingers=True))
    assert list(chains) == list(FINGERS) and all(chain.shape == (4, 3) for chain in chains.values())
    thumb, *fingers = chains.values()
    assert np.linalg.norm(thumb[-1] - [1.15, 0, 0.38]) < 0.04  # the thumb's tip, forward
    assert [round(float(chain[-1, 2]), 1) for chain in fingers] == [0.1, 0.0, -0.0, -0.1]
    assert np.allclose([chain[-1, 0] for chain in fingers], 1.475, atol=0.02)  # at the fingertips
    assert all(1.2 <= chain[0, 0] <= 1.35 for chain in fingers)  # from the knuckles
    steps = np.linalg.norm(np.diff(fingers[0], axis=0), axis=1)
    assert np.allclose(steps, steps.mean(), rtol=0.05)  # evenly along the finger
    assert finger_chains(wrist, elbow, *hand_mesh(fingers=False)) == {}  # a mitten and its thumb


@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
@pytest.mark.parametrize("seed, facing", [(50, "+z"), (8, "+z"), (31, "+z"), (50, "+x")])  # T pose, relaxed, a robot in the A pose
def test_a_fingered_humanoids_template_names_each_finger_mixamos_way_where_the_finger_is(seed: int, facing: str) -> None:
    draft, mesh = procedural_humanoid(seed)
    assert "fingers" in draft.tags
    turn = np.eye(3) if facing == "+z" else np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # a quarter turn about Y
    mesh = Mesh.from_arrays(mesh.vertices @ turn.T, mesh.faces)
    skeleton = Rigger(template="mixamo").skeleton(mesh)
    assert skeleton.names[: len(MIXAMO)] == MIXAMO and list(skeleton.parents[: len(MIXAMO)]) == MIXAMO_PARENTS
    truth = dict(zip(draft.skeleton.names, draft.skeleton.joints @ turn.T))
    for side in SIDES:
        hand = skeleton.names.index(f"mixamorig:{side}Hand")
        for finger in FINGERS:
            chain = [skeleton.names.index(f"mixamorig:{side}Hand{finger}{i}") for i in range(1, 5)]
            assert list(skeleton.parents[chain]) == [hand, *chain[:-1]]
            middle = skeleton.joints[chain].mean(axis=0)
            drawn = {name: at for name, at in truth.items() if name.startswith(side.lower() + "_")
                     and name.rstrip("123").split("_")[-1] in {f.lower() for f in FINGERS}}
            nearest = min(drawn, key=lambda name: np.linalg.norm(drawn[name] - middle))
            assert nearest.startswith(f"{side.lower()}_{finger.lower()}")


@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
@pytest.mark.parametrize("seed", [2, 14, 16])  # a robot and humans with mittens, thumbs apart
def test_a_mitten_handed_humanoids_template_has_no_fingers(seed: int) -> None:
    draft, mesh = procedural_humanoid(seed)
    assert "left_hand" in draft.skeleton.names  # the mitten's joint
    names = Rigger(template="mixamo").skeleton(mesh).names
    assert names[: len(MIXAMO)] == MIXAMO and not any(f"Hand{finger}" in name for name in names for finger in FINGERS)


@requires_shared
@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
@pytest.mark.parametrize("name", HUMANOIDS)
def test_each_rigged_humanoids_template_is_exactly_mixamos_25_joints(name: str) -> None:
    assert Rigger(template="mixamo").skeleton(load_mesh(RIGGED / f"{name}.obj")).names == MIXAMO


def test_fingers_are_named_by_where_they_leave_the_hand_with_a_gap_where_one_did_not_part() -> None:
    # reach along the forearm, and how far forward: a thumb near the wrist, then the four across
    assert finger_names(np.array([0.05, 0.15, 0.16, 0.15, 0.13]), np.array([0.12, 0.06, 0.0, -0.06, -0.12])) == list(FINGERS)
    # no thumb parted: the front finger is the index, not a thumb
    assert finger_names(np.array([0.16, 0.17, 0.16]), np.array([0.06, 0.0, -0.06])) == ["Index", "Middle", "Ring"]
    # the ring finger did not part: the last is the pinky, two steps on
    assert finger_names(np.array([0.05, 0.15, 0.16, 0.13]), np.array([0.12, 0.06, 0.0, -0.12])) == [
        "Thumb", "Index", "Middle", "Pinky"]


@pytest.mark.skipif(not landmarks_path().is_file(), reason="no landmark finder is installed")
def test_the_template_samples_the_surface_once_the_points_the_selector_reads(monkeypatch: pytest.MonkeyPatch) -> None:
    sample = trimesh.sample.sample_surface
    calls = []
    monkeypatch.setattr(trimesh.sample, "sample_surface", lambda *args, **kwargs: calls.append(1) or sample(*args, **kwargs))
    skeleton = Rigger(template="mixamo").skeleton(procedural_humanoid(8)[1])
    assert skeleton.names[: len(MIXAMO)] == MIXAMO and len(calls) == 1
