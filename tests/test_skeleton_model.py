"""The skeleton transformer: its KV cache matches a full pass, a tiny model learns one skeleton, and
grounding added to a trained model starts from that model's function; the curve-skeleton prior a
guided model reads."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import TRAIN, requires_shared
from rigcli.data.build import unit_cube_sample
from rigcli.data.dataset import is_held_out
from rigcli.data.synth.generate import generate
from rigcli.eval.skeleton import cd_j2j, skeleton_metrics
from rigcli.geometry import bone_segments, point_segment_distances
from rigcli.io.mesh import load_mesh
from rigcli.io.npz import write_articulation_npz
from rigcli.io.rignet import read_rignet
from rigcli.layers import KVCache, farthest_points
from rigcli.models import skeleton_path
from rigcli.pipeline import Rigger
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skeleton.generate import choose, load_model, model_inputs, prior_input, vote
from rigcli.skeleton.model import SkeletonModelConfig, SkeletonTransformer
from rigcli.skeleton.postprocess import postprocess
from rigcli.skeleton.prior import onto_curve, prior_bones
from rigcli.skeleton.train import Example, load_examples, make_batch, validation
from rigcli.skeleton.tokens import BINS, BOS, EOS, VOCAB_SIZE, decode, dequantize, encode, quantize, with_markers

TINY = SkeletonModelConfig(width=64, heads=4, shape_tokens=8, encoder_layers=1, decoder_layers=2,
                           fourier_frequencies=4, max_bones=10)
TINY_GROUNDED = dataclasses.replace(TINY, grounded=True)
TINY_GUIDED = dataclasses.replace(TINY, grounded=True, prior_bones=6)
CONFIGS = pytest.mark.parametrize("config", [TINY, TINY_GROUNDED, TINY_GUIDED], ids=["plain", "grounded", "guided"])


def random_prior(config: SkeletonModelConfig, batch: int = 1) -> torch.Tensor | None:
    return torch.rand(batch, config.prior_bones, 6) - 0.5 if config.prior_bones else None


def test_kv_cache_returns_every_position_so_far_keeps_the_rows_asked_and_refuses_more_than_it_holds() -> None:
    cache = KVCache(5)
    first, second = torch.rand(2, 3, 3, 4), torch.rand(2, 3, 2, 4)
    cache.extend(first, -first)
    key, value = cache.extend(second, -second)
    assert torch.equal(key, torch.cat([first, second], dim=2)) and torch.equal(value, -key)
    with pytest.raises(ValueError):
        cache.extend(second[:, :, :1], second[:, :, :1])
    cache = KVCache(5)
    cache.extend(first, -first)
    cache.keep(torch.tensor([1]))
    key, value = cache.extend(second[1:, :, :1], -second[1:, :, :1])
    assert torch.equal(key, torch.cat([first[1:], second[1:, :, :1]], dim=2)) and torch.equal(value, -key)


@CONFIGS
def test_kv_cache_gives_the_same_logits_as_a_full_pass(config: SkeletonModelConfig) -> None:
    torch.manual_seed(0)
    model = SkeletonTransformer(config).eval()
    with torch.no_grad():  # grounding starts at zero; make it count here
        for parameter in model.parameters():
            parameter.add_(0.05 * torch.randn_like(parameter))
    points = torch.rand(1, 256, 6) - 0.5
    tokens = torch.randint(0, 128, (1, 13))
    shape, prior = model.condition(points, random_prior(config))
    bones = None if prior is None else prior.bones
    full = model.decode(torch.cat([shape, model.embed(tokens)], dim=1), 0, unplaced=bones)[:, -tokens.shape[1] :]
    caches = [KVCache(config.prior_bones + config.max_sequence) for _ in model.blocks]
    steps = [model.decode(torch.cat([shape, model.embed(tokens[:, :1])], dim=1), 0, caches, bones)[:, -1:]]
    for i in range(1, tokens.shape[1]):
        steps.append(model.decode(model.embed(tokens[:, i : i + 1]), shape.shape[1] + i, caches))
    assert torch.allclose(torch.cat(steps, dim=1), full, atol=1e-5)
    # Step i predicts bone token i from the inputs so far, whatever the length of the call it is in.
    one_by_one = [model.log_probs(step, i, prior, tokens[:, : i + 1]) for i, step in enumerate(steps)]
    assert torch.allclose(torch.cat(one_by_one, dim=1), model.log_probs(full, 0, prior, tokens), atol=1e-4)


def test_grounding_added_to_a_trained_model_starts_from_its_function() -> None:
    torch.manual_seed(0)
    plain = SkeletonTransformer(TINY).eval()
    grounded = SkeletonTransformer(TINY_GROUNDED).eval()
    missing, unexpected = grounded.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and {"encoder.anchor.weight", "coordinate.weight"} <= set(missing)
    points = torch.rand(2, 256, 6) - 0.5
    tokens = torch.randint(0, 128, (2, 13))
    with torch.no_grad():
        assert torch.allclose(plain(points, tokens), grounded(points, tokens))
        grounded.coordinate.weight.normal_(std=0.1)
        assert not torch.allclose(plain(points, tokens), grounded(points, tokens))


def test_farthest_points_spread_over_the_cloud() -> None:
    torch.manual_seed(0)
    clusters = torch.cat([torch.rand(1, 100, 3) * 0.01, 1 + torch.rand(1, 100, 3) * 0.01], dim=1)
    first, second = farthest_points(clusters, 2)[0]
    assert first == 0 and second >= 100
    cloud = torch.rand(1, 500, 3)
    chosen = cloud[0, farthest_points(cloud, 16)[0]]
    spread = torch.pdist(chosen).min()
    assert spread > 2 * torch.pdist(cloud[0, :16]).min()


@pytest.mark.slow
@CONFIGS
def test_tiny_model_overfits_one_skeleton(config: SkeletonModelConfig) -> None:
    torch.manual_seed(0)
    # Joints on bin centres, so the only error left is the model's.
    joints = dequantize(quantize(np.array([[0, 0, -0.3], [0, 0, 0], [0, 0, 0.3], [-0.25, 0, 0.1], [0.25, 0, 0.1]])))
    skeleton = Skeleton(joints, [-1, 0, 1, 1, 1], ["hips", "spine", "head", "arm_l", "arm_r"])
    tokens = torch.tensor(with_markers(encode(skeleton, "hier")))[None]
    points = torch.rand(1, 256, 6) - 0.5
    prior = random_prior(config)
    model = SkeletonTransformer(config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(150):
        loss = model(points, tokens, prior)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < 0.05
    joints, bones = decode(model.eval().generate(points[0], None if prior is None else prior[0])[0])
    generated = postprocess(joints, bones, root=0)
    assert 100 * cd_j2j(generated, skeleton) < 0.5
    assert len(generated) == len(skeleton)


def five_joints() -> Skeleton:
    joints = np.array([[0, 0, -0.3], [0, 0, 0], [0, 0, 0.3], [-0.25, 0, 0.1], [0.4, 0, 0.1]])
    return Skeleton(joints, [-1, 0, 1, 1, 1], ["hips", "spine", "head", "arm_l", "arm_r"])


def test_the_prior_keeps_the_longest_bones_and_repeats_a_short_skeleton() -> None:
    skeleton = five_joints()
    longest = prior_bones(skeleton, 2)
    assert np.allclose(longest, [[0, 0, 0, 0.4, 0, 0.1], [0, 0, -0.3, 0, 0, 0]])  # parent end first
    repeated = prior_bones(skeleton, 9)
    bones = {tuple(row) for row in np.hstack([skeleton.joints[skeleton.bones[:, 0]], skeleton.joints[skeleton.bones[:, 1]]])}
    assert len(repeated) == 9 and {tuple(row) for row in repeated} == bones
    single = Skeleton(np.array([[0.1, 0.2, 0.3]]), [-1], ["root"])
    assert np.allclose(prior_bones(single, 3), [0.1, 0.2, 0.3, 0.1, 0.2, 0.3])


def test_a_training_batch_moves_the_prior_with_the_shape() -> None:
    skeleton = five_joints()  # taken as Y-up, as shards are
    cloud = np.hstack([np.random.default_rng(0).uniform(-0.5, 0.5, (200, 3)), np.tile([0.0, 1.0, 0.0], (200, 1))])
    example = Example(cloud, skeleton, "five", prior_bones(skeleton, 4))
    points, tokens, prior = make_batch([example], "spatial", 64, augmented=True)(torch.Generator().manual_seed(1), 3)
    assert points.shape == (3, 64, 6) and prior.shape == (3, 4, 6)
    for row, bones in zip(tokens, prior):
        joints, _ = decode([int(t) for t in row[1:] if t < 128])
        # Every prior bone end is the skeleton's joint, turned, scaled and shifted with it: within half a bin.
        gaps = np.linalg.norm(bones.reshape(-1, 1, 3).numpy() - joints[None], axis=2).min(axis=1)
        assert gaps.max() < 0.5 * np.sqrt(3) / 128 + 1e-6
    assert not torch.allclose(prior[0], prior[1])  # and the augmentation did move it


def test_validation_scores_every_held_out_sample_once() -> None:
    rng = np.random.default_rng(0)
    cloud = np.hstack([rng.uniform(-0.5, 0.5, (200, 3)), np.tile([0.0, 1.0, 0.0], (200, 1))])
    skeleton = five_joints()
    samples = [Example(cloud, Skeleton(skeleton.joints * (1 - 0.1 * i), skeleton.parents, skeleton.names), f"s{i}")
               for i in range(6)]
    torch.manual_seed(0)
    model = SkeletonTransformer(TINY).eval()
    loss = lambda chosen: validation(chosen, "spatial", 64, generated=0)(model)["loss"]
    assert loss(samples) == pytest.approx(np.mean([loss([sample]) for sample in samples]), rel=1e-6)


def test_a_guided_model_reads_the_prior_in_the_frame_of_its_points() -> None:
    mesh = load_mesh(Path(__file__).resolve().parents[1] / "examples" / "mannequin.obj")
    cloud, curve, _ = model_inputs(mesh, SkeletonTransformer(dataclasses.replace(TINY, points=2048)))
    prior = prior_bones(curve, 16)
    assert cloud.shape == (2048, 6) and prior.shape == (16, 6)
    ends = prior.reshape(-1, 3)
    # The curve skeleton runs inside the solid: among the points, not beside them. The mannequin
    # stands on z, the paper's vertical, so its prior must too.
    assert (ends >= cloud[:, :3].min(axis=0) - 0.01).all() and (ends <= cloud[:, :3].max(axis=0) + 0.01).all()
    assert np.ptp(ends[:, 2]) > 0.6
    nearest = np.linalg.norm(ends[:, None] - cloud[None, :, :3], axis=2).min(axis=1)
    assert nearest.max() < 0.1


def test_side_by_side_decoding_matches_one_at_a_time() -> None:
    torch.manual_seed(0)
    model = SkeletonTransformer(TINY_GUIDED).eval()
    points, prior = torch.rand(256, 6) - 0.5, random_prior(TINY_GUIDED)[0]
    greedy = model.generate(points, prior)
    assert model.generate(points, prior, count=3) == greedy * 3
    sampled = model.generate(points, prior, count=4, temperature=1.0, generator=torch.Generator().manual_seed(1))
    assert sampled == model.generate(points, prior, count=4, temperature=1.0, generator=torch.Generator().manual_seed(1))
    assert len({tuple(tokens) for tokens in sampled}) > 1
    # Each row stops on its own: whole bones, at most max_bones of them, only bins.
    for tokens in sampled:
        assert len(tokens) % 6 == 0 and 0 < len(tokens) <= 6 * TINY_GUIDED.max_bones and max(tokens) < 128


@pytest.mark.slow
def test_draws_that_end_early_leave_the_batch_without_disturbing_the_others() -> None:
    model, _ = load_model(skeleton_path("spatial"))
    mesh = load_mesh(Path(__file__).resolve().parents[1] / "examples" / "mannequin.obj")
    cloud, curve, _ = model_inputs(mesh, model)
    points, prior = torch.tensor(cloud, dtype=torch.float32), prior_input(model, curve)
    sampled = model.generate(points, prior, count=6, temperature=1.0, top_p=0.5, generator=torch.Generator().manual_seed(0))
    assert len({len(tokens) for tokens in sampled}) > 2
    # Every token drawn is in the nucleus that a full pass over its own row gives: no row was
    # decoded from another's cache after the batch shrank.
    with torch.no_grad():
        shape, encoded = model.condition(points[None], prior[None])
    for tokens in sampled:
        inputs = torch.tensor([[BOS, *tokens]])
        with torch.no_grad():
            hidden = model.decode(torch.cat([shape, model.embed(inputs)], dim=1), 0, unplaced=encoded.bones)
            log_probs = model.log_probs(hidden[:, -inputs.shape[1] : -1], 0, encoded, inputs)[0]
        steps = torch.arange(len(tokens))
        allowed = (torch.arange(VOCAB_SIZE) < BINS).repeat(len(tokens), 1)
        allowed[(steps % 6 == 0) & (steps > 0), EOS] = True  # between bones the sequence may end
        probabilities = log_probs.masked_fill(~allowed, -math.inf).softmax(dim=-1)
        drawn = probabilities.gather(1, torch.tensor(tokens)[:, None])
        # What is likelier than a token of the nucleus weighs less than top_p.
        assert ((probabilities * (probabilities > drawn)).sum(dim=1) < 0.5 + 1e-4).all()


def test_the_copy_head_follows_the_coordinates_already_written() -> None:
    model = SkeletonTransformer(TINY_GUIDED).eval()
    copy = model.copy
    with torch.no_grad():  # no learned preference and copy only: what is left is the distance match
        copy.query.weight.zero_()
        copy.query.bias.zero_()
        copy.gate.bias.fill_(20.0)
    prior = torch.tensor([[[-0.3, -0.2, -0.1, 0.3, 0.2, 0.4]] * 6])  # two ends, apart on every axis
    _, encoded = model.condition(torch.rand(1, 256, 6) - 0.5, prior)
    ends = quantize(prior[0, 0].reshape(2, 3).numpy())
    uniform = torch.full((1, 2, 131), -math.log(131))
    for end in ends:
        inputs = torch.tensor([[BOS, *end[:2]]])  # this joint's x, then x and y, written
        log_probs = copy(torch.zeros(1, 2, TINY_GUIDED.width), uniform, 1, encoded, inputs)
        assert log_probs[0, 0, :128].argmax() == end[1] and log_probs[0, 1, :128].argmax() == end[2]


def test_one_draw_is_kept_settled_onto_the_curve_skeleton_and_garbage_makes_none() -> None:
    curve = five_joints()
    near = Skeleton(dequantize(quantize(curve.joints + [0.02, 0.01, 0.0])), curve.parents, curve.names)  # off its bones
    chosen = choose([list(encode(near, "spatial"))], "spatial", np.zeros((8, 6)), curve)
    assert len(chosen) == 5 and 100 * cd_j2j(chosen, curve) < 1.0  # back on the curve
    assert point_segment_distances(chosen.joints, bone_segments(curve)).max() < 1e-9
    assert choose([[5, 5, 5, 5, 5, 5]], "spatial", np.zeros((8, 6)), curve) is None


def test_several_draws_keep_the_curve_joints_a_quarter_of_them_agree_on() -> None:
    joints = np.array([[0, 0, -0.3], [0, 0, 0], [0, 0, 0.3], [-0.2, 0, 0.05], [-0.4, 0, 0.1], [0.4, 0, 0.1]])
    curve = Skeleton(joints, [-1, 0, 1, 1, 3, 1], ["hips", "spine", "head", "elbow_l", "hand_l", "hand_r"])
    common = joints[[0, 1, 2, 4, 5]] + 0.02  # 4.4 bins from those five, far from the elbow
    draws = [Skeleton(common, [-1, 0, 1, 1, 1], ["a", "b", "c", "d", "e"])] * 4
    draws.append(Skeleton(joints[:4], [-1, 0, 1, 1], ["a", "b", "c", "d"]))  # the elbow, and no hands
    kept = vote(draws, curve)
    assert kept.names == ("hips", "spine", "head", "hand_l", "hand_r")  # the elbow has 1 draw of 5
    assert list(kept.parents) == [-1, 0, 1, 1, 1]  # the hand hangs from the spine
    assert np.array_equal(kept.joints, joints[[0, 1, 2, 4, 5]])  # where the curve skeleton has them
    with_elbow = vote(draws[3:], curve)  # 1 draw of 2 is a quarter
    assert with_elbow.names == curve.names
    nothing = vote([Skeleton(joints[:2] + 0.3, [-1, 0], ["a", "b"])] * 4, curve)  # the root and spine only
    assert nothing.names == ("hips", "spine")  # the spine branches, so it stays
    assert vote([Skeleton(joints[:2] + 0.3, [-1, 0], ["a", "b"])], Skeleton(joints[:2], [-1, 0], ["a", "b"])) is None


def test_joints_settle_onto_the_nearest_point_of_the_curve_skeletons_bones() -> None:
    curve = Skeleton(np.array([[0, 0, -0.4], [0, 0, 0], [0, 0, 0.4], [0.3, 0, 0]]), [-1, 0, 1, 1], ["a", "b", "c", "d"])
    joints = np.array([[0.05, 0, -0.2], [0, 0.03, 0.5], [0.2, 0.1, 0.02], [-0.1, -0.1, 0.01]])
    settled = onto_curve(joints, curve)
    assert np.allclose(settled, [[0, 0, -0.2], [0, 0, 0.4], [0.2, 0, 0], [0, 0, 0.01]])


@pytest.mark.slow
def test_a_raised_copy_gate_samples_joints_at_the_priors_bone_ends() -> None:
    torch.manual_seed(0)
    model = SkeletonTransformer(TINY_GUIDED).eval()
    ends = torch.tensor([[-0.4, -0.3, -0.2], [-0.1, 0.2, 0.35], [0.2, -0.1, 0.0], [0.4, 0.4, -0.4]])
    prior = torch.cat([ends[[0, 1, 2, 0, 1, 2]], ends[[1, 2, 3, 3, 3, 1]]], dim=1)  # (6,6): ends 25+ bins apart on x
    sampled = model.generate(torch.rand(256, 6) - 0.5, prior, count=4, temperature=1.0,
                             generator=torch.Generator().manual_seed(0), copy_boost=30.0)
    for tokens in sampled:
        joints, _ = decode(tokens)
        # Each coordinate lands within the copy kernel's reach (6 bins) of one end's.
        gaps = np.abs(joints[:, None] - ends.numpy()[None]).max(axis=2).min(axis=1)
        assert gaps.max() < 6.5 / 128
    unboosted = model.generate(torch.rand(256, 6) - 0.5, prior, count=4, temperature=1.0,
                               generator=torch.Generator().manual_seed(0))
    far = [np.abs(decode(t)[0][:, None] - ends.numpy()[None]).max(axis=2).min(axis=1).max() for t in unboosted]
    assert max(far) > 6.5 / 128  # the untrained decoder alone samples anywhere


def test_joints_that_would_all_merge_on_the_curve_skeleton_stay_as_drawn() -> None:
    skeleton = five_joints()
    speck = Skeleton(np.array([[0, 0, 0], [0, 0, 0.005]]), [-1, 0], ["a", "b"])  # a blob's curve skeleton: under a merge
    chosen = choose([list(encode(skeleton, "spatial"))] * 2, "spatial", np.zeros((8, 6)), speck)  # no vote on it
    assert len(chosen) == 5 and 100 * cd_j2j(chosen, skeleton) < 1.0  # within quantization


def test_prior_cache_is_read_by_sample_and_gains_the_samples_it_lacks(tmp_path: Path) -> None:
    rigs = [generate(seed, category).rig for seed, category in ((1, "humanoid"), (2, "quadruped"))]
    samples = [unit_cube_sample(rig, f"s{i}", "synth") for i, rig in enumerate(rigs)]
    data, cache = tmp_path / "data", tmp_path / "priors.pt"
    data.mkdir()
    write_articulation_npz(data / "a.npz", samples[:1])
    first = load_examples(data, 100, (), 8, cache)
    assert [e.uuid for e in first] == ["s0"] and first[0].prior.shape == (8, 6)
    marked = {"s0": np.zeros((8, 6), np.float32)}  # a cached prior is read, never recomputed
    torch.save(marked, cache)
    write_articulation_npz(data / "b.npz", samples[1:])
    both = {e.uuid: e.prior for e in load_examples(data, 100, (), 8, cache)}
    assert not both["s0"].any() and np.abs(both["s1"]).max() > 0.1
    assert sorted(torch.load(cache, weights_only=False)) == ["s0", "s1"]


@pytest.mark.slow
@requires_shared
def test_the_shipped_skeleton_of_a_held_out_artist_model_is_no_worse_than_the_baseline() -> None:
    # quaternius_Pug is one of data/train's models held out of training. `rig`'s default skeleton
    # (selector, 8 draws, vote) is a thinned, moved baseline: a little worse on CD-J2J there
    # (6.08 against 5.85) with fewer joints (41 against 47), better on J2B and B2B (3.96 / 4.87
    # against 4.23 / 5.28). Mixed-up frames, a broken selector or vote land far off all three.
    assert is_held_out("quaternius_Pug", 3)
    mesh = load_mesh(TRAIN / "quaternius_Pug.obj")
    truth, _ = read_rignet(TRAIN / "quaternius_Pug_rig.txt")
    cube = UnitCube.fit(mesh.vertices)
    shipped, baseline = (Rigger(generator=generator).skeleton(mesh) for generator in ("transformer", "geometric"))
    ours, theirs = skeleton_metrics(shipped, truth, cube), skeleton_metrics(baseline, truth, cube)
    assert len(shipped) <= len(baseline)
    assert ours["cd_j2j"] < theirs["cd_j2j"] + 0.5
    assert ours["cd_j2b"] < theirs["cd_j2b"] + 0.1 and ours["cd_b2b"] < theirs["cd_b2b"] + 0.1
