"""Diffusion skinning: the schedule, the denoiser's joint masking, overfitting one rig, and the weights it gives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from conftest import RIGGED, requires_shared
from rigcli.data.build import unit_cube_sample
from rigcli.data.synth.generate import generate
from rigcli.eval.skinning import skinning_metrics
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import skinning_path
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh
from rigcli.skinning.diffusion import DDPMSchedule
from rigcli.skinning.heat import skinning_prior
from rigcli.skinning.model import POINT_COLUMNS, SkinningDenoiser, SkinningModelConfig
from rigcli.skinning import predict
from rigcli.skinning.predict import candidate_joints, diffusion_weights, load_denoiser
from rigcli.skinning.train import make_batch, masked_mse, skin_example, validation

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TINY = SkinningModelConfig(width=32, heads=2, latents=16, shape_tokens=4, blocks_per_stage=1, pair_width=16, points=256)


def test_oracle_denoiser_walks_ddim_back_to_the_clean_sample() -> None:
    schedule = DDPMSchedule()
    generator = torch.Generator().manual_seed(0)
    x0 = torch.rand(2, 50, 7, generator=generator) * 2 - 1
    noise = torch.randn(x0.shape, generator=generator, dtype=torch.float64).float()
    levels = schedule.timesteps(25)
    assert levels[0] == 999 and levels[-1] == 0 and len(levels) == 25
    x = schedule.add_noise(x0, noise, torch.full((2,), levels[0]))
    assert torch.corrcoef(torch.stack([x.flatten(), noise.flatten()]))[0, 1] > 0.99  # the top level is noise
    for level, next_level in zip(levels, [*levels[1:], None]):
        x = schedule.step(x0, level, next_level, x)
        if next_level is not None:  # with the true x0, each step lands where add_noise would put it
            expected = schedule.add_noise(x0, noise, torch.full((2,), next_level))
            torch.testing.assert_close(x, expected, atol=1e-5, rtol=0)
    torch.testing.assert_close(x, x0)


def scrambled(config: SkinningModelConfig) -> SkinningDenoiser:
    """A model whose every layer matters (the zero-initialized residual head and gates are randomized)."""
    torch.manual_seed(0)
    model = SkinningDenoiser(config)
    for parameter in model.parameters():
        if not parameter.abs().sum():
            torch.nn.init.normal_(parameter, std=0.2)
    return model.eval()


def random_points(rng: np.random.Generator, count: int) -> torch.Tensor:
    """`(1,count,POINT_COLUMNS)` points with every column uniform in [-0.5, 0.5]."""
    return torch.tensor(rng.uniform(-0.5, 0.5, (1, count, POINT_COLUMNS)), dtype=torch.float32)


def test_unused_joint_slots_change_nothing() -> None:
    model = scrambled(TINY)
    rng = np.random.default_rng(1)
    points, queries = random_points(rng, 64), random_points(rng, 40)
    joints = torch.tensor(rng.uniform(-0.4, 0.4, (1, 5, 3)), dtype=torch.float32)
    prior = torch.softmax(torch.randn(1, 64, 5), -1)
    query_prior = torch.softmax(torch.randn(1, 40, 5), -1)
    noised = torch.randn(1, 64, 5)
    t = torch.tensor([400])

    def run(slots: int) -> torch.Tensor:
        """The outputs with the 5 joints padded to `slots`, the padding filled with junk."""
        pad = slots - 5

        def junk(*shape: int) -> torch.Tensor:
            return torch.randn(*shape) * 3

        mask = torch.arange(slots)[None] < 5
        with torch.no_grad():
            out = model(points, torch.cat([noised, junk(1, 64, pad)], -1), torch.cat([prior, 0 * junk(1, 64, pad)], -1),
                        torch.cat([joints, junk(1, pad, 3)], 1), torch.cat([joints, junk(1, pad, 3)], 1), mask, t,
                        queries, torch.cat([query_prior, 0 * junk(1, 40, pad)], -1))
        assert not out[..., 5:].any()
        return out[..., :5]

    torch.testing.assert_close(run(5), run(9), atol=1e-5, rtol=0)
    torch.testing.assert_close(run(5), run(16), atol=1e-5, rtol=0)


@pytest.mark.slow
def test_tiny_model_overfits_one_rig() -> None:
    sample = unit_cube_sample(generate(3, "humanoid").rig, "one", "humanoid")
    example = skin_example(sample)
    schedule = DDPMSchedule()
    torch.manual_seed(0)
    model = SkinningDenoiser(TINY)
    batch = make_batch([example], schedule, TINY, queries=256)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-2)
    for step in range(300):
        loss = masked_mse(model, batch(torch.Generator().manual_seed(step), 4))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    scores = validation([example], TINY, queries=1024)(model.eval())
    assert scores["l1"] < 0.85 * scores["prior_l1"], scores


def test_candidates_are_the_prior_joints_with_their_parents_and_children() -> None:
    # A chain 0-1-2-3 with a branch 4 off joint 1; joints past the skeleton's 5 are padding.
    parents = np.array([-1, 0, 1, 2, 1])
    prior = torch.zeros(3, 7)
    prior[0, 2] = 1  # mid-chain: its parent and its child
    prior[1, 0] = 1  # the root: its child
    prior[2, [3, 4]] = 0.5  # a leaf and the branch: their parents
    expected = torch.zeros(3, 7, dtype=torch.bool)
    expected[0, [1, 2, 3]] = expected[1, [0, 1]] = expected[2, [1, 2, 3, 4]] = True
    assert torch.equal(candidate_joints(prior, parents), expected)


@pytest.mark.slow
def test_weights_are_nonnegative_rows_of_one_and_big_skeletons_keep_the_prior() -> None:
    mesh = load_mesh(EXAMPLES / "mannequin.obj")
    skeleton = read_rignet(EXAMPLES / "mannequin_rig.txt")[0]
    prior = skinning_prior(mesh.vertices, mesh.faces, skeleton)
    weights = diffusion_weights(mesh, skeleton, prior, scrambled(TINY))
    assert weights.shape == prior.shape
    assert weights.min() >= 0
    np.testing.assert_allclose(weights.sum(axis=1), 1, atol=1e-5)
    # The (scrambled) model moves weight to the prior's joints' parents and children, but no further.
    allowed = candidate_joints(torch.tensor(prior), skeleton.parents).numpy()
    assert (weights[~allowed] == 0).all()
    assert np.abs(weights - prior).sum(axis=1).mean() > 0.02
    small = scrambled(SkinningModelConfig(**{**TINY.to_dict(), "max_joints": len(skeleton) - 1}))
    assert diffusion_weights(mesh, skeleton, prior, small) is prior


@pytest.mark.slow
def test_one_part_meshes_blend_the_model_with_the_prior_and_others_take_the_model(
        monkeypatch: pytest.MonkeyPatch) -> None:
    mannequin = load_mesh(EXAMPLES / "mannequin.obj")
    skeleton = read_rignet(EXAMPLES / "mannequin_rig.txt")[0]
    # A second part: a small box inside the torso, not joined to the body.
    box = trimesh.creation.box([0.05] * 3)
    box.apply_translation(skeleton.joints[0])
    two_parts = Mesh(np.vstack([mannequin.vertices, box.vertices]),
                     np.vstack([mannequin.faces, box.faces + len(mannequin.vertices)]))
    model = scrambled(TINY)
    for mesh, one_part in ((mannequin, True), (two_parts, False)):
        prior = skinning_prior(mesh.vertices, mesh.faces, skeleton)
        blended = diffusion_weights(mesh, skeleton, prior, model)
        monkeypatch.setattr(predict, "ONE_PART_TRUST", 1.0)
        alone = diffusion_weights(mesh, skeleton, prior, model)
        monkeypatch.undo()
        expected = predict.ONE_PART_TRUST * alone + (1 - predict.ONE_PART_TRUST) * prior if one_part else alone
        np.testing.assert_allclose(blended, expected, atol=1e-6)
        assert np.abs(alone - prior).sum(axis=1).mean() > 0.02


@pytest.mark.slow
@requires_shared
def test_shipped_model_improves_on_the_prior_where_it_is_worst() -> None:
    # A 13-part robot from the test set, never trained on: the prior's L1 there is 0.72, among its worst.
    mesh = load_mesh(RIGGED / "godot_platformer_enemy.obj")
    skeleton, truth = read_rignet(RIGGED / "godot_platformer_enemy_rig.txt", len(mesh.vertices))
    prior = skinning_prior(mesh.vertices, mesh.faces, skeleton)
    cube = UnitCube.fit(mesh.vertices)
    before = skinning_metrics(prior, truth, skeleton, mesh.vertices, cube)
    after = skinning_metrics(diffusion_weights(mesh, skeleton, prior, load_denoiser(skinning_path())), truth, skeleton,
                             mesh.vertices, cube)
    assert after["avg_l1"] < 0.6 * before["avg_l1"]
    assert after["deformation"] < 0.8 * before["deformation"]


def test_part_features_reach_the_output_but_not_before_training() -> None:
    rng = np.random.default_rng(2)
    points, queries = random_points(rng, 64), random_points(rng, 40)
    joints = torch.tensor(rng.uniform(-0.4, 0.4, (1, 3, 3)), dtype=torch.float32)
    prior, query_prior = torch.softmax(torch.randn(1, 64, 3), -1), torch.softmax(torch.randn(1, 40, 3), -1)
    mask = torch.ones(1, 3, dtype=torch.bool)

    def outputs(model: SkinningDenoiser, parts: float) -> torch.Tensor:
        with torch.no_grad():
            return model(points.index_fill(2, torch.tensor([6, 7]), parts), torch.zeros(1, 64, 3), prior, joints,
                         joints, mask, torch.tensor([100]), queries.index_fill(2, torch.tensor([6, 7]), parts),
                         query_prior)

    fresh = SkinningDenoiser(TINY).eval()
    for name, parameter in fresh.named_parameters():  # all but the part embedding made to matter
        if not parameter.abs().sum() and name != "part_embedding.weight":
            torch.nn.init.normal_(parameter, std=0.2)
    torch.testing.assert_close(outputs(fresh, 1.0), outputs(fresh, 0.1))
    trained = scrambled(TINY)
    assert (outputs(trained, 1.0) - outputs(trained, 0.1)).abs().max() > 1e-3


def test_the_schedule_travels_with_the_checkpoint_and_old_files_get_the_default(tmp_path: Path) -> None:
    model = SkinningDenoiser(TINY, DDPMSchedule(steps=200, beta_end=0.03))
    config = {"kind": "skinning", **TINY.to_dict()}
    torch.save({"model": model.state_dict(), "model_config": {**config, "schedule": model.schedule.to_dict()}},
               tmp_path / "new.pt")
    torch.save({"model": model.state_dict(), "model_config": config}, tmp_path / "old.pt")
    loaded = load_denoiser(tmp_path / "new.pt").schedule
    assert loaded.to_dict() == {"steps": 200, "beta_start": 1e-4, "beta_end": 0.03}
    assert torch.equal(loaded.alphas_cumprod, model.schedule.alphas_cumprod)
    assert load_denoiser(tmp_path / "old.pt").schedule.to_dict() == DDPMSchedule().to_dict()
