"""The bone heat refiner: rig runs it in numpy as torch runs it, a zero correction is the prior, and its
second pass reads how the first weighted each part."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import RIGGED, TRAIN, requires_shared
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import refiner_path
from rigcli.skinning.heat import bones, heat_weights, skinning_prior, welded_surface
from rigcli.skinning.refine import (CANDIDATES, FLOOR, Refiner, RefinerConfig, candidate_features, candidate_shares,
                                   context_features, load_refiner, on_bones)
from rigcli.skinning.refiner_net import RefinerNet
from rigcli.rig import Skeleton, top_k_weights
from test_skinning_prior import two_fingers, with_ring


def random_refiner(seed: int = 0) -> RefinerNet:
    """A refiner whose corrections are far from zero, and its inputs standardized as training does."""
    torch.manual_seed(seed)
    model = RefinerNet(RefinerConfig())
    for parameter in model.parameters():
        torch.nn.init.normal_(parameter, std=0.5)
    return model.eval()


def arrays(model: torch.nn.Module) -> dict[str, np.ndarray]:
    return {name: tensor.detach().numpy() for name, tensor in model.state_dict().items()}


def candidates_of(vertices: np.ndarray, faces: np.ndarray, skeleton: Skeleton) -> tuple:
    """The welded surface, and its candidates, their features and which are real."""
    surface = welded_surface(vertices, faces)
    heads, tails = bones(surface.cube.apply(skeleton.joints), skeleton.parents)
    return surface, *candidate_features(surface, heads, tails, skeleton.parents, heat_weights(surface, heads, tails))


def test_rig_runs_the_refiner_in_numpy_as_torch_runs_it(tmp_path) -> None:
    surface, candidates, features, real = candidates_of(*two_fingers())
    # Five joints for six candidates: the sixth is padding.
    assert real.all(axis=0).tolist() == [True] * 5 + [False]
    model = random_refiner()
    first = candidate_shares(features[..., 1], real, 0)
    both = np.concatenate([features, context_features(surface.parts, candidates, real, first, 5)], axis=-1)
    with torch.no_grad():
        theirs = [model(torch.as_tensor(f), second).numpy() for f, second in ((features, False), (both, True))]
    assert min(np.abs(t).max() for t in theirs) > 1
    torch.save({"model": model.state_dict(), "model_config": {"kind": "refiner", **model.config.to_dict()}},
               tmp_path / "refiner.pt")
    refiner = load_refiner(tmp_path / "refiner.pt")
    np.testing.assert_allclose(refiner.corrections("first", features), theirs[0], atol=1e-5)
    np.testing.assert_allclose(refiner.corrections("second", both), theirs[1], atol=1e-5)


def test_with_no_correction_the_refiner_gives_the_prior() -> None:
    vertices, faces, skeleton = two_fingers()
    model = RefinerNet(RefinerConfig())
    weights = Refiner(arrays(model), model.config)(vertices, faces, skeleton)
    np.testing.assert_allclose(weights, skinning_prior(vertices, faces, skeleton, threshold=FLOOR), atol=1e-5)


def test_a_skeleton_of_fewer_bones_than_candidates_keeps_each_bones_weight() -> None:
    # Two joints for six candidates: the padding repeats the weaker bone, which keeps its share.
    vertices, faces, _ = two_fingers()
    skeleton = Skeleton(np.array([[-0.4, 0.2, 0.2], [-0.65, 1.5, 0.2]]), np.array([-1, 0]), ["palm", "finger"])
    model = RefinerNet(RefinerConfig())
    weights = Refiner(arrays(model), model.config)(vertices, faces, skeleton)
    prior = skinning_prior(vertices, faces, skeleton, threshold=FLOOR)
    assert ((prior > 0).sum(axis=1) == 2).sum() > 100
    np.testing.assert_allclose(weights, prior, atol=1e-5)


def test_the_second_pass_reads_how_the_first_weighted_each_part_on_its_own() -> None:
    vertices, faces, skeleton = two_fingers()
    vertices, faces = with_ring(vertices, faces)
    surface, candidates, features, real = candidates_of(vertices, faces, skeleton)
    assert np.bincount(surface.parts).tolist() == [len(surface.vertices) - 8, 8]
    first = candidate_shares(features[..., 1], real, 0)
    context = context_features(surface.parts, candidates, real, first, len(skeleton))
    share, weights = (on_bones(candidates, real, shares, len(skeleton)) for shares in (context[..., 1], first))
    # Every vertex of a part sees the mean of the first pass's weights over that part alone.
    for part in (0, 1):
        np.testing.assert_allclose(share[surface.parts == part], np.broadcast_to(
            weights[surface.parts == part].mean(axis=0), (np.sum(surface.parts == part), len(skeleton))), atol=1e-6)
    assert np.abs(share[surface.parts == 1][0] - share[surface.parts == 0][0]).max() > 0.1
    # Each vertex's strongest candidate in its part's weighting scores 1 over that strongest.
    np.testing.assert_allclose(context[..., 2].max(axis=1), 1, atol=1e-6)


@requires_shared
@pytest.mark.slow
def test_the_shipped_refiner_weights_a_rigged_model_closer_to_the_artist_than_the_prior() -> None:
    if not refiner_path().is_file():
        pytest.skip("no refiner is shipped")
    name = "quaternius_Trex"
    mesh = load_mesh(RIGGED / f"{name}.obj")
    skeleton, truth = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    refined = load_refiner(refiner_path())(mesh.vertices, mesh.faces, skeleton)
    prior = skinning_prior(mesh.vertices, mesh.faces, skeleton)
    assert refined.shape == prior.shape and np.allclose(refined.sum(axis=1), 1, atol=1e-5)
    assert ((refined > 0).sum(axis=1) <= CANDIDATES).all()
    l1 = [np.abs(w - truth.toarray()).sum(axis=1).mean() for w in (refined, prior)]
    assert l1[0] < l1[1]


@requires_shared
@pytest.mark.slow
def test_the_skinning_benchmark_scores_the_refined_weights_as_rig_writes_them(monkeypatch) -> None:
    if not refiner_path().is_file():
        pytest.skip("no refiner is shipped")
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from skinning_quality import methods

    mesh = load_mesh(RIGGED / "quaternius_Dolphin.obj")
    skeleton, _ = read_rignet(RIGGED / "quaternius_Dolphin_rig.txt", len(mesh.vertices))
    scored, _ = methods(None, 1.0, refiner_path(), 4)["refined"](mesh, skeleton)
    index, top = top_k_weights(load_refiner(refiner_path())(mesh.vertices, mesh.faces, skeleton), 4)
    written = np.zeros(scored.shape)
    np.put_along_axis(written, index, top, axis=1)
    assert ((scored > 0).sum(axis=1) <= 4).all() and np.allclose(scored, written)


def test_the_training_poses_move_weighted_vertices_as_the_deformation_benchmark_does() -> None:
    from rigcli.skinning.lbs import linear_blend_skinning, pose_transforms, random_pose
    from rigcli.skinning.train_refiner import posed_candidates

    vertices, faces, skeleton = two_fingers()
    surface, candidates, features, real = candidates_of(vertices, faces, skeleton)
    shares = candidate_shares(features[..., 1], real, 0)
    posed = posed_candidates(surface, skeleton, candidates, poses=2)
    # The benchmark's poses, drawn from the same seed, and its skinning of the same weights.
    rng, cube_skeleton = np.random.default_rng(0), surface.cube.apply_skeleton(skeleton)
    for pose in range(2):
        transforms = pose_transforms(cube_skeleton, random_pose(cube_skeleton, rng))
        expected = linear_blend_skinning(surface.vertices, on_bones(candidates, real, shares, len(skeleton)), transforms)
        np.testing.assert_allclose((shares[..., None] * posed[:, :, pose]).sum(axis=1), expected, atol=1e-5)
        assert np.abs(expected - surface.vertices).max() > 0.01


@requires_shared
@pytest.mark.slow
def test_rig_train_refiner_writes_a_checkpoint_rig_reads(tmp_path) -> None:
    from rigcli.skinning.train_refiner import train_refiner
    from rigcli.training import TrainConfig

    data = tmp_path / "rigs"
    data.mkdir()
    for rig in sorted(TRAIN.glob("q_*_rig.txt"))[:15]:
        name = rig.name[: -len("_rig.txt")]
        for suffix in (".obj", "_rig.txt"):
            (data / f"{name}{suffix}").symlink_to(TRAIN / f"{name}{suffix}")
    config = TrainConfig(steps=20, batch_size=256, warmup_steps=2, checkpoint_every=20, validate_every=20)
    last = train_refiner(data, tmp_path / "run", RefinerConfig(), config)
    assert len(list((tmp_path / "run" / "cache").glob("*.npz"))) == 15
    assert "held_out_l1" in (tmp_path / "run" / "train.log").read_text()
    vertices, faces, skeleton = two_fingers()
    weights = load_refiner(last)(vertices, faces, skeleton)
    np.testing.assert_allclose(weights.sum(axis=1), 1, atol=1e-5)


def test_without_an_installed_refiner_the_weights_are_the_prior_and_rig_says_so(
    monkeypatch: pytest.MonkeyPatch, tmp_path, caplog: pytest.LogCaptureFixture
) -> None:
    from rigcli.skinning import refine

    monkeypatch.setattr(refine, "refiner_path", lambda: tmp_path / "refiner.pt")
    refine.shipped_refiner.cache_clear()
    try:
        with caplog.at_level("WARNING", logger="rigcli"):
            assert refine.shipped_refiner() is None
    finally:
        refine.shipped_refiner.cache_clear()
    assert "no skinning refiner is installed" in caplog.text and str(tmp_path) in caplog.text
