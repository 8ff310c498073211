"""Skeleton and skinning metrics, and `rig-eval` on the artist-rigged development models."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
import trimesh
from click.testing import CliRunner

from conftest import RIGGED, requires_shared, rigged_models
from rigcli.cli.common import run
from rigcli.cli.eval import command
from rigcli.errors import InputError
from rigcli.eval.skeleton import animator_root, cd_b2b, cd_j2b, cd_j2j, pelvis, root_distance, skeleton_metrics
from rigcli.eval.skinning import average_l1, deformation_error, influence_precision_recall, skinning_metrics
from rigcli.io.rignet import read_rignet, write_rignet
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton

MODEL = "godot_platformer_enemy"


def load(name: str):
    vertices = np.asarray(trimesh.load(RIGGED / f"{name}.obj", process=False).vertices)
    skeleton, weights = read_rignet(RIGGED / f"{name}_rig.txt", len(vertices))
    return vertices, skeleton, weights


def test_a_hand_made_rig_scores_the_hand_computed_distances_and_influences() -> None:
    # A 2-unit arm along x, predicted along y instead, on a mesh 2 units wide: in its unit cube each
    # skeleton's far joint, and on average each bone sample, is half a unit from the other's.
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 2, 0]])
    truth = Skeleton(np.array([[0.0, 0, 0], [2, 0, 0]]), np.array([-1, 0]), ["a", "b"])
    predicted = Skeleton(np.array([[0.0, 0, 0], [0, 2, 0]]), np.array([-1, 0]), ["a", "b"])
    scores = skeleton_metrics(predicted, truth, UnitCube.fit(vertices))
    assert scores == pytest.approx({"cd_j2j": 50, "cd_j2b": 50, "cd_b2b": 50}, rel=1e-9)
    # One vertex of four split half and half where the artist gave it wholly to the root: half of
    # its influences are right (precision, per vertex, 7/8 in all) and it is off by 1 in L1.
    gt = np.array([[1.0, 0], [1, 0], [0, 1], [0, 1]])
    pred = np.array([[1.0, 0], [0.5, 0.5], [0, 1], [0, 1]])
    skinning = skinning_metrics(pred, gt, truth, vertices, UnitCube.fit(vertices))
    assert skinning["precision"] == pytest.approx(87.5) and skinning["recall"] == pytest.approx(100)
    assert skinning["avg_l1"] == pytest.approx(0.25)
    assert skinning["deformation"] > 0


@requires_shared
def test_a_small_shift_is_the_joint_distance_and_bounds_the_bone_distances() -> None:
    vertices, skeleton, _ = load("quaternius_Trex")
    cube = UnitCube.fit(vertices)
    joints = cube.apply(skeleton.joints)
    spacing = np.linalg.norm(joints[:, None] - joints[None], axis=2)
    d = spacing[spacing > 0].min() / 4
    direction = np.array([1.0, 2.0, -2.0]) / 3
    shifted = skeleton.transformed(1.0, d * direction / cube.scale)
    scores = skeleton_metrics(shifted, skeleton, cube)
    assert scores["cd_j2j"] == pytest.approx(100 * d, rel=1e-9)
    # Every shifted joint and bone sample has its original within d; the bones may pass closer.
    assert 0 < scores["cd_j2b"] <= 100 * d * (1 + 1e-9)
    assert 0 < scores["cd_b2b"] <= 100 * d * (1 + 1e-9)


def test_a_shift_off_a_flat_skeleton_is_every_distance() -> None:
    joints = np.array([[0.0, 0, 0], [0.3, 0, 0], [0.3, 0.2, 0], [-0.2, 0.1, 0]])
    flat = Skeleton(joints, np.array([-1, 0, 1, 0]), ["a", "b", "c", "d"])
    lifted = flat.transformed(1.0, [0, 0, 0.01])
    # Nothing on the lifted skeleton is closer than 0.01 to the plane of the other.
    for distance in (cd_j2j, cd_j2b, cd_b2b):
        assert distance(lifted, flat) == pytest.approx(0.01, rel=1e-12)


def test_a_single_joint_is_its_own_bone() -> None:
    arm = Skeleton(np.array([[0.0, 0, 0], [1, 0, 0]]), np.array([-1, 0]), ["a", "b"])
    point = Skeleton(np.array([[0.0, 1, 0]]), np.array([-1]), ["p"])
    expected_j2j = (1 + (1 + np.sqrt(2)) / 2) / 2
    assert cd_j2j(point, arm) == pytest.approx(expected_j2j)
    # The arm's joints see only the point; the point's nearest arm bone point is (0,0,0).
    assert cd_j2b(point, arm) == pytest.approx(expected_j2j)
    # Samples along the arm lie between 1 and sqrt(2) from the point.
    assert (1 + 1) / 2 < cd_b2b(point, arm) < (1 + np.sqrt(2)) / 2


def test_precision_and_recall_count_influences_above_1e_4() -> None:
    gt = np.array([[1.0, 0, 0], [0.5, 0.5, 0], [0.2, 0.3, 0.5]])
    pred = np.array([[0.6, 0.4, 0], [0.5, 0.49995, 0.00005], [0, 0, 1.0]])
    # Per vertex (precision, recall): (1/2, 1), (1, 1) as 5e-5 is no influence, (1, 1/3).
    precision, recall = influence_precision_recall(pred, gt)
    assert precision == pytest.approx((0.5 + 1 + 1) / 3)
    assert recall == pytest.approx((1 + 1 + 1 / 3) / 3)
    assert influence_precision_recall(scipy.sparse.csr_matrix(pred), gt) == (precision, recall)


@requires_shared
def test_moving_weight_to_the_root_gives_the_hand_computed_l1() -> None:
    vertices, skeleton, weights = load(MODEL)
    gt = weights.toarray()
    root = np.zeros_like(gt)
    root[:, skeleton.root] = 1
    share = 0.3
    pred = (1 - share) * gt + share * root
    # Row difference is share * (root - gt): |1 - g_root| + sum of the others = 2 (1 - g_root).
    expected = np.mean(2 * share * (1 - gt[:, skeleton.root]))
    assert expected > 0.1
    assert average_l1(pred, weights) == pytest.approx(expected)
    assert deformation_error(pred, gt, skeleton, vertices) > 0


@requires_shared
def test_deformation_error_is_measured_in_the_unit_cube() -> None:
    vertices, skeleton, weights = load(MODEL)
    pred = 0.5 * weights.toarray() + 0.5 / len(skeleton)
    error = skinning_metrics(pred, weights, skeleton, vertices, UnitCube.fit(vertices))["deformation"]
    scale, offset = 37.0, np.array([5.0, -2.0, 1.0])
    moved = skinning_metrics(
        pred, weights, skeleton.transformed(scale, offset), vertices * scale + offset,
        UnitCube.fit(vertices * scale + offset),
    )["deformation"]
    assert 1e-3 < error < 0.5
    assert moved == pytest.approx(error, rel=1e-9)


def test_weights_on_different_skeletons_are_refused() -> None:
    with pytest.raises(InputError, match="same skeleton"):
        average_l1(np.eye(3), np.eye(3)[:, :2])


@requires_shared
def test_rig_eval_scores_a_model_against_itself_and_writes_json(tmp_path: Path) -> None:
    rig = RIGGED / f"{MODEL}_rig.txt"
    report = tmp_path / "scores.json"
    result = CliRunner().invoke(command, [str(rig), str(rig), "--json", str(report)])
    assert result.exit_code == 0, result.output
    assert MODEL in result.output and "100.0" in result.output
    scores = json.loads(report.read_text())
    expected = {"cd_j2j": 0, "cd_j2b": 0, "cd_b2b": 0}
    expected |= {"precision": 100, "recall": 100, "avg_l1": 0, "deformation": 0}
    assert scores["missing"] == []
    assert scores["models"][MODEL] == scores["mean"] == pytest.approx(expected, abs=1e-12)


@requires_shared
def test_rig_eval_pairs_a_dataset_by_name_and_reports_the_missing(tmp_path: Path) -> None:
    names = rigged_models()[:3]
    for name in names[:2]:
        shutil.copy(RIGGED / f"{name}_rig.txt", tmp_path)
    report = tmp_path / "scores.json"
    arguments = ["--dataset", str(RIGGED), "--pred", str(tmp_path), "--json", str(report)]
    result = CliRunner().invoke(command, arguments)
    assert result.exit_code == 0, result.output
    scores = json.loads(report.read_text())
    assert sorted(scores["models"]) == names[:2]
    assert names[2] in scores["missing"] and len(scores["missing"]) == len(rigged_models()) - 2
    assert scores["mean"]["precision"] == 100


@requires_shared
def test_rig_eval_skips_skinning_on_another_skeleton(tmp_path: Path) -> None:
    vertices, skeleton, weights = load(MODEL)
    leaf = next(j for j in range(len(skeleton)) if len(skeleton.children(j)) == 0)
    keep = np.arange(len(skeleton)) != leaf
    # The leaf's weight goes to its parent: a full rig, but on one joint fewer.
    merged = weights.toarray()
    merged[:, skeleton.parents[leaf]] += merged[:, leaf]
    parents = np.cumsum(keep)[skeleton.parents[keep]] - 1
    parents[skeleton.parents[keep] < 0] = -1
    pruned = Skeleton(skeleton.joints[keep], parents, [n for n, k in zip(skeleton.names, keep) if k])
    pred = tmp_path / "pruned_rig.txt"
    write_rignet(pred, pruned, merged[:, keep])
    report = tmp_path / "scores.json"
    result = CliRunner().invoke(command, [str(pred), str(RIGGED / f"{MODEL}_rig.txt"), "--json", str(report)])
    assert result.exit_code == 0, result.output
    scores = json.loads(report.read_text())["models"][MODEL]
    assert set(scores) == {"cd_j2j", "cd_j2b", "cd_b2b"} and scores["cd_j2j"] > 0


@requires_shared
def test_rig_eval_malformed_file_is_one_line_and_nonzero(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad_rig.txt"
    bad.write_text("joints hips 0 0 0\njoints spine 0 1\nroot hips\n")
    with pytest.raises(SystemExit) as exit:
        run(command, [str(bad), str(RIGGED / f"{MODEL}_rig.txt"), "--json", str(tmp_path / "out.json")])
    assert exit.value.code != 0
    error = capsys.readouterr().err
    assert len(error.strip().splitlines()) == 1 and "Traceback" not in error
    assert "bad_rig.txt:2" in error
    assert not (tmp_path / "out.json").exists()


@requires_shared
def test_rig_eval_without_a_mesh_warns_and_scores_the_skeleton_only(tmp_path: Path, caplog) -> None:
    rig = Path(shutil.copy(RIGGED / f"{MODEL}_rig.txt", tmp_path))
    alone = CliRunner().invoke(command, [str(rig), str(rig), "--json", str(tmp_path / "alone.json")])
    assert alone.exit_code == 0 and "no mesh" in caplog.text
    assert set(json.loads((tmp_path / "alone.json").read_text())["mean"]) == {"cd_j2j", "cd_j2b", "cd_b2b"}
    mesh = ["--mesh", str(RIGGED / f"{MODEL}.obj"), "--json", str(tmp_path / "mesh.json")]
    caplog.clear()
    given = CliRunner().invoke(command, [str(rig), str(rig), *mesh])
    assert given.exit_code == 0 and "no mesh" not in caplog.text
    assert json.loads((tmp_path / "mesh.json").read_text())["mean"]["recall"] == 100


def test_the_pelvis_is_the_first_joint_named_hips_or_pelvis_of_no_side() -> None:
    def named(*names: str) -> Skeleton:
        return Skeleton(np.zeros((len(names), 3)), np.array([-1] + [0] * (len(names) - 1)), names)

    assert pelvis(named("root", "BackHip.L", "l_hip", "RightHip", "Hips", "pelvis")) == 4
    assert pelvis(named("MASTER", "hip.R", "LeftHip", "chest")) is None


def rig_of(name: str) -> tuple:
    """`(skeleton, weights, vertices)` of a `data/rigged` model."""
    vertices = trimesh.load(RIGGED / f"{name}.obj", process=False).vertices
    return *read_rignet(RIGGED / f"{name}_rig.txt", len(vertices)), vertices


@requires_shared
def test_the_root_an_animator_moves_is_the_body_under_a_weightless_ground_control() -> None:
    # Quaternius' spider hangs its body and legs from a weightless "Root" on the ground.
    truth, weights, vertices = rig_of("quaternius_Spider")
    assert truth.names[truth.root] == "Root"
    body = animator_root(truth, weights, vertices)
    assert truth.names[body] == "Body"
    assert root_distance(truth, truth, body, vertices) > 0  # the control is away from the body
    # Its frog hangs a weightless "Body" above its back from the ground "root", and the hips from that.
    frog, weights, vertices = rig_of("quaternius_Frog")
    hips = animator_root(frog, weights, vertices)
    assert frog.names[hips] == "Hips" and vertices[:, 1].min() < frog.joints[hips, 1] < vertices[:, 1].max()
    # A weighted root is the root, wherever it is.
    figure = rig_of("khronos_RiggedFigure")
    assert animator_root(*figure) == figure[0].root
    assert root_distance(figure[0], figure[0], figure[0].root, figure[2]) == 0

