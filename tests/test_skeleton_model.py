"""The skeleton transformer: its KV cache matches a full pass, and a tiny model learns one skeleton."""

from __future__ import annotations

import numpy as np
import torch

from rigcli.eval.skeleton import cd_j2j
from rigcli.rig import Skeleton
from rigcli.skeleton.model import SkeletonModelConfig, SkeletonTransformer
from rigcli.skeleton.postprocess import postprocess
from rigcli.skeleton.tokens import decode, dequantize, encode, quantize, with_markers

TINY = SkeletonModelConfig(width=64, heads=4, shape_tokens=8, encoder_layers=1, decoder_layers=2,
                           fourier_frequencies=4, max_bones=10)


def test_kv_cache_gives_the_same_logits_as_a_full_pass() -> None:
    torch.manual_seed(0)
    model = SkeletonTransformer(TINY).eval()
    points = torch.rand(1, 256, 6) - 0.5
    tokens = torch.randint(0, 128, (1, 13))
    shape = model.encoder(points)
    full = model.decode(torch.cat([shape, model.token_embedding(tokens)], dim=1), 0)
    caches = [{} for _ in model.blocks]
    prefix = model.decode(torch.cat([shape, model.token_embedding(tokens[:, :1])], dim=1), 0, caches)
    steps = [prefix[:, -1]]
    for i in range(1, tokens.shape[1]):
        steps.append(model.decode(model.token_embedding(tokens[:, i : i + 1]), shape.shape[1] + i, caches)[:, -1])
    assert torch.allclose(torch.stack(steps, dim=1), full[:, shape.shape[1] - 1 + 1 :], atol=1e-5)


def test_tiny_model_overfits_one_skeleton() -> None:
    torch.manual_seed(0)
    # Joints on bin centres, so the only error left is the model's.
    joints = dequantize(quantize(np.array([[0, 0, -0.3], [0, 0, 0], [0, 0, 0.3], [-0.25, 0, 0.1], [0.25, 0, 0.1]])))
    skeleton = Skeleton(joints, [-1, 0, 1, 1, 1], ["hips", "spine", "head", "arm_l", "arm_r"])
    tokens = torch.tensor(with_markers(encode(skeleton, "hier")))[None]
    points = torch.rand(1, 256, 6) - 0.5
    model = SkeletonTransformer(TINY)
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
