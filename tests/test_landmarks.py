"""The landmark finder and the Mixamo template it places: its numpy forward pass, the artists' names
it learns from, sides, and the template skeleton on real humanoids."""

from __future__ import annotations

import numpy as np
import torch

from rigcli.skeleton.landmarks import LANDMARKS, PAIRS, LandmarkConfig, LandmarkFinder, sided
from rigcli.skeleton.train_landmarks import LandmarkHead, landmark_distances, landmark_joints


def test_rig_runs_the_landmark_head_in_numpy_as_torch_runs_it() -> None:
    config = LandmarkConfig(width=32, hidden=16)
    torch.manual_seed(0)
    head = LandmarkHead(config).eval()
    hidden = np.random.default_rng(0).normal(size=(9, 32)).astype(np.float32)
    joints = np.random.default_rng(1).normal(size=(9, 3))
    mask = torch.ones(1, 9, dtype=torch.bool)
    with torch.no_grad():
        positions, logit = head(torch.as_tensor(hidden)[None], torch.as_tensor(joints, dtype=torch.float32)[None], mask)
    finder = LandmarkFinder(config, {name: tensor.numpy() for name, tensor in head.state_dict().items()})
    np.testing.assert_allclose(finder.positions(hidden, joints), positions[0].numpy(), atol=1e-5)
    assert abs(finder.humanoid(hidden) - torch.sigmoid(logit[0]).item()) < 1e-5


def test_a_pair_counts_in_its_nearer_order_and_gets_its_sides_from_x() -> None:
    target = torch.zeros(1, len(LANDMARKS), 3)
    target[0, PAIRS[:, 0], 0], target[0, PAIRS[:, 1], 0] = 1.0, -1.0  # left at +X
    found = target.clone()
    found[0, PAIRS[0].tolist()] = found[0, PAIRS[0, ::-1].tolist()]  # the shoulders the other way round
    known = torch.ones(1, len(LANDMARKS), dtype=torch.bool)
    assert landmark_distances(found, target, known, torch.ones(1)).abs().max() == 0
    placed = sided(found[0].numpy())
    assert placed["LeftShoulder"][0] == 1.0 and placed["RightShoulder"][0] == -1.0


def test_the_artists_names_give_the_landmarks_and_the_chest_is_the_highest_spine_joint() -> None:
    names = ("pelvis", "spine_01", "spine_02", "neck_01", "head", "thigh_l", "calf_l", "foot_l", "thigh_r", "calf_r",
             "foot_r", "clavicle_l", "upperarm_l", "lowerarm_l", "hand_l", "clavicle_r", "upperarm_r", "lowerarm_r", "hand_r")
    parents = np.array([-1, 0, 1, 2, 3, 0, 5, 6, 0, 8, 9, 2, 11, 12, 13, 2, 15, 16, 17])
    joints = dict(zip(LANDMARKS, landmark_joints(names, parents)))
    assert joints["Hips"] == 0 and joints["Spine2"] == 2 and joints["Neck"] == 3 and joints["Head"] == 4
    assert joints["LeftHand"] == 14 and joints["RightForeArm"] == 17 and joints["LeftShoulder"] == 11
    assert joints["LeftToeBase"] == -1
    assert landmark_joints(("root", "a", "b"), np.array([-1, 0, 1])) is None
