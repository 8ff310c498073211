"""The joint selector: its features, pruning a curve skeleton, training, and the shipped weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from conftest import RIGGED, fit_briefly, requires_shared
from rigcli.cli.train import command as train_command
from rigcli.eval.skeleton import skeleton_metrics
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import selector_path
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skeleton.frames import from_paper_frame, vertical_turns
from rigcli.skeleton.generate import at_own_turn, learned_skeleton, selector_inputs, turned_selector_states
from rigcli.skeleton.select import (Selector, SelectorConfig, joint_features, joint_inputs, joint_patches, keep_mask,
                                   load_selector, move_and_keep, prune, turned_inputs)
from rigcli.skeleton.selector_net import JointSelector, load_joint_selector, predict
from rigcli.skeleton.train_selector import CurveExample, make_batch, selection_loss, validation


def arm_curve() -> Skeleton:
    """A root, a spine joint that branches, a head, and an arm of three joints along a line."""
    joints = np.array([[0, 0, -0.3], [0, 0, 0], [0, 0, 0.3], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
    return Skeleton(joints, np.array([-1, 0, 1, 1, 3, 4]), ("root", "spine", "head", "a1", "a2", "a3"))


def test_pruning_keeps_the_marked_joints_and_the_root_and_reattaches_children() -> None:
    kept = prune(arm_curve(), np.array([0, 0, 1, 0, 0, 1], bool))
    assert kept.names == ("root", "head", "a3")
    assert list(kept.parents) == [-1, 0, 0]  # the head and the hand hang from the root


def test_features_say_degree_thickness_and_distances_along_the_curve() -> None:
    curve = arm_curve()
    cloud = np.concatenate([curve.joints + [0, 0.05, 0]] * 32)  # the surface 0.05 above each joint
    features = joint_features(curve, cloud)
    assert features.shape == (6, 14)
    assert list(features[:, :4].argmax(axis=1)) == [1, 3, 1, 2, 2, 1]  # degree one-hot: none, 1, 2, 3+
    assert np.allclose(features[:, 4:7], 0.05)  # the nearest surface points are 0.05 away
    assert np.allclose(features[4, 10:12], [0.1, 0.2])  # a2: 0.1 to the hand's tip, 0.2 to the spine
    assert np.isclose(features[4, 9], -1.0)  # a straight line: its two bones point opposite ways


def test_patches_hold_the_way_to_each_nearest_surface_point_and_its_normal() -> None:
    joints = np.array([[0.0, 0, 0], [0.3, 0, 0]])
    cloud = np.concatenate([np.column_stack([joints + [0, 0.05, 0], np.tile([0, 1, 0], (2, 1))])] * 40)
    patches = joint_patches(joints, cloud).reshape(2, -1, 6)
    assert patches.shape == (2, 32, 6)  # 40 points above each joint, the nearest 32 read
    assert np.allclose(patches, [0, 0.05, 0, 0, 1, 0])


@pytest.mark.slow
def test_a_tiny_selector_learns_which_joints_to_keep_and_where_to_move_them() -> None:
    curve = arm_curve()
    cloud = np.concatenate([np.column_stack([curve.joints + [0, 0.05, 0], np.tile([0, 1, 0], (6, 1))])] * 32)
    # An artist skips the arm's middle joints and puts the hand's a little short of the curve's tip.
    truth = np.concatenate([curve.joints[[0, 1, 2]], [[0.27, 0, 0]]])
    nearest = np.linalg.norm(curve.joints[:, None] - truth[None], axis=2).argmin(axis=1)
    example = CurveExample(curve, cloud[:, :3].mean(axis=0), joint_patches(curve.joints, cloud),
                           joint_features(curve, cloud), truth[nearest] - curve.joints, truth, "arm")
    config = SelectorConfig(width=32, heads=2, layers=1, threshold=0.5)
    torch.manual_seed(0)
    model = JointSelector(config)
    assert fit_briefly(model, selection_loss, make_batch([example]), 300, 3e-3) < 0.05
    selector = Selector(config, arrays(model))
    chosen = move_and_keep(curve, *selector.decide(selector.hidden(*joint_inputs(selector, curve, cloud))), config)
    assert chosen.names == ("root", "spine", "head", "a3")
    assert np.abs(chosen.joints - truth).max() < 0.01


def arrays(model: torch.nn.Module) -> dict[str, np.ndarray]:
    return {name: tensor.detach().numpy() for name, tensor in model.state_dict().items()}


@requires_shared
@pytest.mark.skipif(not selector_path().is_file(), reason="no joint selector is installed")
def test_rig_runs_the_shipped_selector_in_numpy_as_torch_runs_it() -> None:
    mesh = load_mesh(RIGGED / "quaternius_Spider.obj")  # 91 curve joints, every kind of branch
    numpy_model, torch_model = load_selector(selector_path()), load_joint_selector(selector_path())
    cloud, curve, _ = selector_inputs(mesh, numpy_model.config.points)
    inputs = (curve.joints - cloud[:, :3].mean(axis=0), joint_patches(curve.joints, cloud), joint_features(curve, cloud))
    for ours, theirs in zip(numpy_model.decide(numpy_model.hidden(*inputs)), predict(torch_model, *inputs)):
        np.testing.assert_allclose(ours, theirs, atol=1e-5)


def test_several_curves_at_once_get_each_its_own_states() -> None:
    torch.manual_seed(0)
    model = Selector(SelectorConfig(width=32, heads=2, layers=2), arrays(JointSelector(SelectorConfig(width=32, heads=2, layers=2))))
    curve = arm_curve()
    cloud = np.random.default_rng(0).normal(size=(64, 6)) * 0.2
    inputs = joint_inputs(model, curve, cloud)
    turns = [turned_inputs(*inputs, turn) for turn in vertical_turns(3)]
    together = model.hidden(*(np.stack(parts) for parts in zip(*turns)))
    np.testing.assert_allclose(together, [model.hidden(*parts) for parts in turns], atol=1e-5)
    assert not np.allclose(together[0], together[1], atol=1e-3)  # a turn changes the states


def test_at_least_the_two_likeliest_joints_are_kept() -> None:
    apart = np.eye(4, 3)
    assert list(keep_mask(np.array([0.3, 0.9, 0.02, 0.5]), apart, 0.4, 0.05)) == [False, True, False, True]
    assert list(keep_mask(np.array([0.01, 0.04, 0.02, 0.03]), apart, 0.05, 0.05)) == [False, True, False, True]


def test_a_kept_joint_drops_the_less_likely_ones_within_the_spacing() -> None:
    joints = np.array([[0.0, 0, 0], [0.03, 0, 0], [0.06, 0, 0], [0.5, 0, 0]])
    keep = keep_mask(np.array([0.6, 0.9, 0.7, 0.2]), joints, 0.1, 0.05)
    assert list(keep) == [False, True, False, True]  # the likeliest of the three close ones, and the far one


def test_export_sets_a_selectors_threshold_and_refuses_it_for_another_kind(tmp_path) -> None:
    config = SelectorConfig(width=32, heads=2, layers=1)
    model = JointSelector(config)
    run = tmp_path / "last.pt"
    torch.save({"model": model.state_dict(), "optimizer": {}, "model_config": {"kind": "selector", **config.to_dict()},
                "step": 7}, run)
    result = CliRunner().invoke(train_command, ["export", str(run), str(tmp_path / "selector.pt"), "--threshold", "0.05"])
    assert result.exit_code == 0, result.output
    shipped = load_selector(tmp_path / "selector.pt")
    assert shipped.config.threshold == 0.05
    assert all(np.array_equal(shipped.weights[name], weights) for name, weights in arrays(model).items())
    assert "optimizer" not in torch.load(tmp_path / "selector.pt", weights_only=True)

    torch.save({"model": {}, "model_config": {"kind": "skinning"}, "step": 1}, run)
    result = CliRunner().invoke(train_command, ["export", str(run), str(tmp_path / "skinning.pt"), "--threshold", "0.05"])
    assert result.exit_code == 2 and "is a skinning checkpoint" in result.output
    assert not (tmp_path / "skinning.pt").exists()


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not selector_path().is_file(), reason="no joint selector is installed")
def test_the_shipped_selector_drops_the_curve_joints_an_artist_would_not_place() -> None:
    # The pineapple's crown makes the curve skeleton branch again and again, into far more joints
    # than the artist placed. A selector that drops the wrong joints, or reads another frame than
    # the curve's, scores no better than the curve.
    mesh = load_mesh(RIGGED / "quaternius_Pineapple.obj")
    truth, _ = read_rignet(RIGGED / "quaternius_Pineapple_rig.txt")
    selector = load_selector(selector_path())
    states = turned_selector_states(mesh, selector, 1)
    kept = learned_skeleton(selector, at_own_turn(states))  # as rig runs it, but for the root finder
    _, curve, cube = states
    curve = Skeleton(cube.invert(from_paper_frame(curve.joints)), curve.parents, curve.names)
    score = lambda s: skeleton_metrics(s, truth, UnitCube.fit(mesh.vertices))["cd_j2j"]
    assert len(kept) < 0.7 * len(curve)
    assert score(kept) < 0.7 * score(curve)


def test_validation_selects_at_the_models_own_threshold() -> None:
    curve = arm_curve()
    cloud = np.concatenate([np.column_stack([curve.joints + [0, 0.05, 0], np.tile([0, 1, 0], (6, 1))])] * 32)
    example = CurveExample(curve, cloud[:, :3].mean(axis=0), joint_patches(curve.joints, cloud),
                           joint_features(curve, cloud), np.zeros((6, 3)), curve.joints, "arm")
    torch.manual_seed(0)
    model = JointSelector(SelectorConfig(width=32, heads=2, layers=1)).eval()
    assert SelectorConfig().threshold == 0.05  # the threshold that ships is the one training validates at
    counts = []
    for threshold in (0.001, 0.999):  # every joint is kept, then the two likeliest and what pruning keeps
        model.config.threshold = threshold
        counts.append(validation([example])(model)["joints"])
    assert counts[0] == 6 and counts[1] < 6
