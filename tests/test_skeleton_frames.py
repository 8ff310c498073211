"""Frames stay straight end to end: a model that memorized one skeleton gives it back in the
mesh's own frame and units (the paper's released code once mixed these frames up)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rigcli.data.build import unit_cube_sample
from rigcli.data.synth.generate import generate
from rigcli.eval.skeleton import cd_j2j
from rigcli.preprocess.normalize import UnitCube
from rigcli.skeleton.frames import from_paper_frame, to_paper_frame, turn_about_vertical
from rigcli.skeleton import generate as generate_module
from rigcli.skeleton.generate import generate_skeleton
from rigcli.skeleton.model import SkeletonModelConfig, SkeletonTransformer
from rigcli.skeleton.train import Example, augment, make_batch


def test_paper_frame_is_z_up_and_invertible() -> None:
    up = np.array([[0.0, 1.0, 0.0, 0.0, 1.0, 0.0]])  # a point and a normal, both up in Y-up
    assert np.allclose(to_paper_frame(up), [[0, 0, 1, 0, 0, 1]])
    points = np.random.default_rng(0).normal(size=(5, 3))
    assert np.allclose(from_paper_frame(to_paper_frame(points)), points)


@pytest.mark.slow
def test_memorized_skeleton_comes_back_in_the_mesh_frame(monkeypatch) -> None:
    sample = generate(7, "mechanism")  # placed at a random scale, offset and orientation
    rig = sample.rig
    stored = unit_cube_sample(rig, "one", sample.category)
    example = Example(stored.points, stored.rig.skeleton, stored.uuid)
    torch.manual_seed(0)
    config = SkeletonModelConfig(width=96, heads=4, shape_tokens=8, encoder_layers=1, decoder_layers=2,
                                 fourier_frequencies=4, max_bones=20, points=256)
    model = SkeletonTransformer(config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    draw = make_batch([example], "hier", point_count=256, augmented=False)
    for step in range(300):
        loss = model(*draw(torch.Generator().manual_seed(step), 2))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    cube = UnitCube.fit(rig.mesh.vertices)
    # The frames alone: joints stay where the model put them rather than settling onto the curve
    # skeleton, and sampled skeletons are not pruned to it (both tested apart), since this
    # memorized car's wheels are off its curve skeleton.
    monkeypatch.setattr(generate_module, "onto_curve", lambda joints, curve: joints)
    monkeypatch.setattr(generate_module, "vote", lambda skeletons, curve: None)
    for draws in (1, 4):  # greedy, and the nearest of sampled skeletons
        skeleton = generate_skeleton(rig.mesh, model.eval(), "hier", draws=draws)
        # Within quantization (a bin is 1/128 of the point cloud's cube) in the mesh's normalized frame.
        assert 100 * cd_j2j(cube.apply_skeleton(skeleton), cube.apply_skeleton(rig.skeleton)) < 1.0
        assert len(skeleton) == len(rig.skeleton)


def test_augmentation_turns_points_and_joints_together() -> None:
    rng = np.random.default_rng(3)
    points = np.hstack([rng.uniform(-0.5, 0.5, (200, 3)), np.tile([1.0, 0.0, 0.0], (200, 1))])
    joints = rng.uniform(-0.4, 0.4, (6, 3))
    turns = []
    for seed in range(50):
        moved, moved_joints = augment(points, joints, np.random.default_rng(seed))
        turns.append(np.degrees(np.arctan2(moved[0, 4], moved[0, 3])))  # the normals carry the turn alone
        # One similarity moves points and joints: fitted on the turned points, it maps the turned joints.
        rotation = turn_about_vertical(turns[-1])
        fit = np.linalg.lstsq(np.c_[points[:, :3] @ rotation.T, np.ones(200)], moved[:, :3], rcond=None)[0]
        np.testing.assert_allclose(fit[:3], fit[0, 0] * np.eye(3), atol=1e-9)
        np.testing.assert_allclose(np.c_[joints @ rotation.T, np.ones(6)] @ fit, moved_joints, atol=1e-9)
    assert np.abs(turns).max() > 90  # any turn about the vertical, not a narrow band
