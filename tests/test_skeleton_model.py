"""The skeleton transformer: its KV cache matches a full pass, a tiny model learns one skeleton, and
grounding added to a trained model starts from that model's function."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from rigcli.eval.skeleton import cd_j2j
from rigcli.layers import farthest_points
from rigcli.rig import Skeleton
from rigcli.skeleton.model import SkeletonModelConfig, SkeletonTransformer
from rigcli.skeleton.postprocess import postprocess
from rigcli.skeleton.tokens import decode, dequantize, encode, quantize, with_markers

TINY = SkeletonModelConfig(width=64, heads=4, shape_tokens=8, encoder_layers=1, decoder_layers=2,
                           fourier_frequencies=4, max_bones=10)
TINY_GROUNDED = dataclasses.replace(TINY, grounded=True)


@pytest.mark.parametrize("config", [TINY, TINY_GROUNDED], ids=["plain", "grounded"])
def test_kv_cache_gives_the_same_logits_as_a_full_pass(config: SkeletonModelConfig) -> None:
    torch.manual_seed(0)
    model = SkeletonTransformer(config).eval()
    with torch.no_grad():  # grounding starts at zero; make it count here
        for parameter in model.parameters():
            parameter.add_(0.05 * torch.randn_like(parameter))
    points = torch.rand(1, 256, 6) - 0.5
    tokens = torch.randint(0, 128, (1, 13))
    shape = model.encoder(points)
    full = model.decode(torch.cat([shape, model.embed(tokens)], dim=1), 0)
    caches = [{} for _ in model.blocks]
    prefix = model.decode(torch.cat([shape, model.embed(tokens[:, :1])], dim=1), 0, caches)
    steps = [prefix[:, -1]]
    for i in range(1, tokens.shape[1]):
        steps.append(model.decode(model.embed(tokens[:, i : i + 1]), shape.shape[1] + i, caches)[:, -1])
    assert torch.allclose(torch.stack(steps, dim=1), full[:, shape.shape[1] - 1 + 1 :], atol=1e-5)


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


@pytest.mark.parametrize("config", [TINY, TINY_GROUNDED], ids=["plain", "grounded"])
def test_tiny_model_overfits_one_skeleton(config: SkeletonModelConfig) -> None:
    torch.manual_seed(0)
    # Joints on bin centres, so the only error left is the model's.
    joints = dequantize(quantize(np.array([[0, 0, -0.3], [0, 0, 0], [0, 0, 0.3], [-0.25, 0, 0.1], [0.25, 0, 0.1]])))
    skeleton = Skeleton(joints, [-1, 0, 1, 1, 1], ["hips", "spine", "head", "arm_l", "arm_r"])
    tokens = torch.tensor(with_markers(encode(skeleton, "hier")))[None]
    points = torch.rand(1, 256, 6) - 0.5
    model = SkeletonTransformer(config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(150):
        loss = model(points, tokens)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < 0.05
    joints, bones = decode(model.eval().generate(points[0]))
    generated = postprocess(joints, bones, root=0)
    assert 100 * cd_j2j(generated, skeleton) < 0.5
    assert len(generated) == len(skeleton)
