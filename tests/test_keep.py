"""The selector's retrained last layer: one target curve joint per artist joint, and the head learning them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import fit_briefly
from rigcli.skeleton.examples import TURNS, RigExample
from rigcli.skeleton.train_keep import KeepHead, keep_loss, make_batch, one_to_one_targets

REACH = 0.0625


def test_one_to_one_targets_keep_one_curve_joint_per_artist_joint() -> None:
    # Three curve joints about the elbow, one at the hand, one far from any artist joint.
    curve = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.3, 0, 0], [0.8, 0, 0]])
    artist = np.array([[0.012, 0, 0], [0.31, 0, 0], [0.5, 0.5, 0]])
    targets = one_to_one_targets(curve, artist, REACH)
    assert targets.tolist() == [-1, 0, -1, 1, -1]


def test_one_to_one_targets_give_a_joint_the_artist_joint_it_alone_can_reach() -> None:
    # The second curve joint is nearest the first artist joint, but the second artist joint can reach no other.
    curve = np.array([[0.0, 0, 0], [0.03, 0, 0]])
    artist = np.array([[0.02, 0, 0], [0.08, 0, 0]])
    assert one_to_one_targets(curve, artist, REACH).tolist() == [0, 1]


@pytest.mark.slow
def test_a_keep_head_learns_to_keep_the_one_curve_joint_an_artist_joint_makes_a_target() -> None:
    rng = np.random.default_rng(0)
    joints = np.repeat(rng.uniform(-0.5, 0.5, size=(1, 6, 3)), TURNS, axis=0).astype(np.float32)
    hidden = np.zeros((TURNS, 6, 8), np.float32)
    hidden[:, 2, 0] = 1.0  # the one the states mark
    artist = joints[:, [2]] + np.float32(0.01)
    example = RigExample(hidden, joints, artist, np.array([-1]), ("hips",), 0, 1.0, "marked")
    torch.manual_seed(0)
    head = KeepHead(8, REACH)
    batch = make_batch([example], [one_to_one_targets(joints[0], artist[0], REACH)])
    assert fit_briefly(head, keep_loss, batch, 300, 3e-2) < 0.1
    with torch.no_grad():
        logits, _ = head(torch.as_tensor(hidden[0]))
    assert torch.argmax(logits).item() == 2 and torch.sigmoid(logits[2]) > 0.5

