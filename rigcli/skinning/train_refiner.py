"""Training the bone heat refiner (refine.py) on a folder of artist rigs (NAME.obj + NAME_rig.txt).

Each rig becomes, once, its welded vertices' candidate features and the artist's weights on those
candidates, cached in the run folder. Every `HELD_OUT`th rig by sorted name is held out, as
`benchmarks/skinning_quality.py --every 14` scores them, and validates: the mean over those meshes
of the average L1 per vertex of the floored weights, beside the prior's.
"""

from __future__ import annotations

import logging
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.skinning.heat import bone_heat
from rigcli.skinning.refine import PART_SIZE, RefinerConfig, candidate_features, candidate_weights
from rigcli.skinning.refiner_net import RefinerNet
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

HELD_OUT = 14
# Weight of the corrections' mean square in the loss.
PENALTY = 0.1


def refiner_example(obj: Path, rig: Path, count: int) -> dict[str, np.ndarray]:
    """One rig's `candidate_features` of its welded vertices, the artist's weights on those
    candidates (`target`), and how many of the mesh's vertices each welded one stands for."""
    mesh = load_mesh(obj)
    skeleton, truth = read_rignet(rig, len(mesh.vertices))
    surface, heads, tails, prior = bone_heat(mesh.vertices, mesh.faces, skeleton)
    candidates, features, real = candidate_features(surface, heads, tails, skeleton.parents, prior, count)
    # Vertices welded into one are at one place with one set of weights (the data's README).
    first = np.empty(len(surface.vertices), int)
    first[surface.vertex_of[::-1]] = np.arange(len(mesh.vertices))[::-1]
    target = np.take_along_axis(truth[first].toarray(), candidates, axis=1) * real
    return {"features": features, "target": target.astype(np.float32), "real": real,
            "count": np.bincount(surface.vertex_of).astype(np.float32)}


def cached_examples(folder: Path, names: list[str], cache: Path, count: int, workers: int = 2) -> list[dict]:
    """`refiner_example` of each rig `names` of `folder`, made once into `cache`."""
    cache.mkdir(parents=True, exist_ok=True)
    missing = [name for name in names if not (cache / f"{name}.npz").exists()]
    with ProcessPoolExecutor(workers) as pool:
        for name, example in zip(missing, pool.map(refiner_example, [folder / f"{n}.obj" for n in missing],
                                                   [folder / f"{n}_rig.txt" for n in missing], [count] * len(missing))):
            np.savez(cache / f"{name}.npz", **example)
            log.info("cached %s", name)
    return [dict(np.load(cache / f"{name}.npz")) for name in names]


def split(folder: Path, exclude: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """The rigs of `folder` to train on and those held out (every `HELD_OUT`th by name, excluded or not)."""
    names = sorted(path.name[: -len("_rig.txt")] for path in folder.glob("*_rig.txt"))
    held = names[::HELD_OUT]
    return [n for n in names if n not in held and not n.startswith(exclude)], held


def mean_l1(model: RefinerNet, examples: list[dict]) -> tuple[float, float]:
    """The refined and the prior's L1 per vertex, each the mean over `examples`' meshes. A candidate
    set holds all of a vertex's weight, so the artist's weight off it counts in full."""
    scores = []
    for example in examples:
        features = torch.as_tensor(example["features"])
        with torch.no_grad():
            corrections = model(features).numpy()
        row = []
        for correction in (corrections, 0 * corrections):
            weights = candidate_weights(example["features"][..., 1], example["real"], correction)
            target = example["target"]
            l1 = np.abs(weights - target).sum(axis=1) + 1 - target.sum(axis=1)
            row.append((l1 * example["count"]).sum() / example["count"].sum())
        scores.append(row)
    refined, prior = np.mean(scores, axis=0)
    return float(refined), float(prior)


def train_refiner(folder: Path, out: Path, model_config: RefinerConfig, config: TrainConfig,
                  exclude: tuple[str, ...] = (), device: str = "cpu", init: Path | None = None) -> Path:
    """Train on `folder`'s rigs but the held-out ones and those whose names start with `exclude`."""
    names, held = split(folder, exclude)
    examples = cached_examples(folder, names, out / "cache", model_config.candidates)
    held_out = cached_examples(folder, held, out / "cache", model_config.candidates)
    features = torch.as_tensor(np.concatenate([e["features"] for e in examples]))
    target = torch.as_tensor(np.concatenate([e["target"] for e in examples]))
    real = torch.as_tensor(np.concatenate([e["real"] for e in examples]))
    # Each mesh weighs the same within its group, and the one-part and the many-part meshes weigh
    # half each, as the benchmarks score them apart: most training meshes have many parts.
    one_part = [bool((e["features"][:, 0, PART_SIZE] == 0).all()) for e in examples]
    group = {True: sum(one_part), False: len(one_part) - sum(one_part)}
    share = torch.as_tensor(np.concatenate([e["count"] / e["count"].sum() / group[one] for e, one in zip(examples, one_part)]))

    model = RefinerNet(model_config)
    model.mean.copy_(features.mean(dim=(0, 1)))
    model.std.copy_(features.std(dim=(0, 1)).clamp_min(1e-3))
    log.info("%d meshes, %d vertices to train on; %d held out", len(examples), len(features), len(held_out))

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        rows = torch.multinomial(share, size, replacement=True, generator=generator)
        return features[rows], target[rows], real[rows]

    def objective(model: torch.nn.Module, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
        # The benchmarks' L1, not a cross-entropy: that one blends a vertex's bones where artists
        # differ. The penalty keeps the prior where the training rigs' artists disagree with it only
        # by their own habits, which rigs from elsewhere do not share.
        features, target, real = inputs
        corrections = model(features)
        logits = (features[..., 1] + corrections).masked_fill(~real, -torch.inf)
        l1 = (torch.softmax(logits, dim=1) - target).abs().sum(dim=1).mean()
        return l1 + PENALTY * (corrections * real).square().mean()

    def validate(model: torch.nn.Module) -> dict[str, float]:
        refined, prior = mean_l1(model, held_out)
        return {"held_out_l1": round(refined, 4), "prior_l1": round(prior, 4)}

    return train(model, {"kind": "refiner", **model_config.to_dict()}, batch, validate, config, out, device,
                 objective, init)
