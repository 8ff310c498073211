"""Training the bone heat refiner (refine.py) on a folder of artist rigs (NAME.obj + NAME_rig.txt).

Each rig becomes, once, its welded vertices' candidate features and the artist's weights on those
candidates, cached in the run folder. The first pass trains on those (in `OUT/first`); then, the first
frozen, the second on them and the first's `context_features`. Every `HELD_OUT`th rig by sorted name
is held out, as `benchmarks/skinning_quality.py --every 14` scores them, and validates: the mean over
those meshes of the average L1 per vertex of the floored weights (the prior's is logged at the start).
The loss is the benchmarks' two measures: that L1 and the deformation error in random poses.
"""

from __future__ import annotations

import logging
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.rig import Skeleton
from rigcli.skinning.heat import Surface, bone_heat, sparse_rows
from rigcli.skinning.lbs import pose_transforms, random_pose
from rigcli.skinning.refine import (FLOOR, PART_SIZE, RefinerConfig, candidate_features, candidate_shares,
                                    context_features)
from rigcli.skinning.refiner_net import RefinerNet
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

HELD_OUT = 14
# Weight of the corrections' mean square in the loss, of the first pass and of the second.
PENALTY = {False: 0.1, True: 0.5}
# Random poses the deformation term moves each vertex by, and that term's weight in the loss.
POSES = 4
DEFORMATION = 5.0


def refiner_example(obj: Path, rig: Path, count: int) -> dict[str, np.ndarray]:
    """One rig's `candidate_features` of its welded vertices, the artist's weights on those
    candidates (`target`), where each candidate alone moves each vertex in random poses (`posed`), how
    many of the mesh's vertices each welded one stands for, and what the second pass's context needs:
    the candidates, the vertices' parts and the count of bones."""
    mesh = load_mesh(obj)
    skeleton, truth = read_rignet(rig, len(mesh.vertices))
    surface, heads, tails, prior = bone_heat(mesh.vertices, mesh.faces, skeleton)
    candidates, features, real = candidate_features(surface, heads, tails, skeleton.parents, prior, count)
    # Vertices welded into one are at one place with one set of weights (the data's README).
    first = np.empty(len(surface.vertices), int)
    first[surface.vertex_of[::-1]] = np.arange(len(mesh.vertices))[::-1]
    target = np.take_along_axis(truth[first].toarray(), candidates, axis=1) * real
    return {"features": features, "target": target.astype(np.float32), "real": real,
            "posed": posed_candidates(surface, skeleton, candidates),
            "count": np.bincount(surface.vertex_of).astype(np.float32), "candidates": candidates,
            "parts": surface.parts, "joints": len(skeleton)}


def posed_candidates(surface: Surface, skeleton: Skeleton, candidates: np.ndarray, poses: int = POSES) -> np.ndarray:
    """`(V,K,poses,3)` where each welded vertex goes, in its unit cube, if each candidate bone alone
    moves it, in each of `poses` random poses (as `deformation_error` poses, seeded)."""
    rng = np.random.default_rng(0)
    skeleton = surface.cube.apply_skeleton(skeleton)
    moved = []
    for _ in range(poses):
        transforms = pose_transforms(skeleton, random_pose(skeleton, rng))[candidates]
        moved.append(np.einsum("vkab,vb->vka", transforms[..., :3, :3], surface.vertices) + transforms[..., :3, 3])
    return np.stack(moved, axis=2).astype(np.float32)


def cached_examples(folder: Path, names: list[str], cache: Path, count: int) -> list[dict]:
    """`refiner_example` of each rig `names` of `folder`, made once into `cache`."""
    cache.mkdir(parents=True, exist_ok=True)
    # A cache made before a key was added to `refiner_example` lacks it: those rigs are made again.
    missing = [name for name in names if not (cache / f"{name}.npz").exists()
               or "posed" not in np.load(cache / f"{name}.npz").files]
    with ProcessPoolExecutor(2) as pool:  # this machine's two cores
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


def mean_l1(examples: list[dict], shares: list[np.ndarray]) -> float:
    """The L1 per vertex of the floored `shares` `(V,K)` of each of `examples`, the mean over its
    meshes. A candidate set holds all of a vertex's weight, so the artist's weight off it counts in full."""
    scores = []
    for example, share in zip(examples, shares):
        target = example["target"]
        l1 = np.abs(sparse_rows(share, FLOOR) - target).sum(axis=1) + 1 - target.sum(axis=1)
        scores.append((l1 * example["count"]).sum() / example["count"].sum())
    return float(np.mean(scores))


def train_refiner(folder: Path, out: Path, model_config: RefinerConfig, config: TrainConfig,
                  exclude: tuple[str, ...] = (), device: str = "cpu", init: Path | None = None) -> Path:
    """Train on `folder`'s rigs but the held-out ones and those whose names start with `exclude`."""
    names, held = split(folder, exclude)
    examples = cached_examples(folder, names, out / "cache", model_config.candidates)
    held_out = cached_examples(folder, held, out / "cache", model_config.candidates)
    torch.manual_seed(config.seed)
    model = RefinerNet(model_config)
    prior = [candidate_shares(e["features"][..., 1], e["real"], 0) for e in held_out]
    log.info("%d meshes, %d vertices to train on; %d held out; held-out prior L1 %.4f", len(examples),
             sum(len(e["features"]) for e in examples), len(held_out), mean_l1(held_out, prior))
    for e in examples + held_out:
        e["base"] = e["features"][..., 1]
    train_pass(model, False, examples, held_out, config, out / "first", device, init)

    model.first.requires_grad_(False)
    for e in examples + held_out:
        with torch.no_grad():
            first = candidate_shares(e["base"], e["real"], model(torch.as_tensor(e["features"])).numpy())
        context = context_features(e["parts"], e["candidates"], e["real"], first, int(e["joints"]))
        e["features"], e["base"] = np.concatenate([e["features"], context], axis=-1), context[..., 0]
    return train_pass(model, True, examples, held_out, config, out, device)


def train_pass(model: RefinerNet, second: bool, examples: list[dict], held_out: list[dict], config: TrainConfig,
               out: Path, device: str, init: Path | None = None) -> Path:
    """Train one pass's corrections of each example's `base` log weights from its `features`."""
    features = torch.as_tensor(np.concatenate([e["features"] for e in examples]))
    base = torch.as_tensor(np.concatenate([e["base"] for e in examples]))
    target = torch.as_tensor(np.concatenate([e["target"] for e in examples]))
    real = torch.as_tensor(np.concatenate([e["real"] for e in examples]))
    posed = torch.as_tensor(np.concatenate([e["posed"] for e in examples]))
    # Each mesh weighs the same within its group, and the one-part and the many-part meshes weigh
    # half each, as the benchmarks score them apart: most training meshes have many parts.
    one_part = [bool((e["features"][:, 0, PART_SIZE] == 0).all()) for e in examples]
    group = {True: sum(one_part), False: len(one_part) - sum(one_part)}
    share = torch.as_tensor(np.concatenate([e["count"] / e["count"].sum() / group[one] for e, one in zip(examples, one_part)]))
    correction = model.second if second else model.first
    correction.mean.copy_(features.mean(dim=(0, 1)))
    correction.std.copy_(features.std(dim=(0, 1)).clamp_min(1e-3))

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        rows = torch.multinomial(share, size, replacement=True, generator=generator)
        return features[rows], base[rows], target[rows], real[rows], posed[rows]

    def objective(model: torch.nn.Module, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
        # The benchmarks' L1, not a cross-entropy: that one blends a vertex's bones where artists
        # differ. The penalty keeps the weights where the training rigs' artists disagree with them
        # only by their own habits, which rigs from elsewhere do not share.
        features, base, target, real, posed = inputs
        corrections = model(features, second)
        logits = (base + corrections).masked_fill(~real, -torch.inf)
        shares = torch.softmax(logits, dim=1)
        l1 = (shares - target).abs().sum(dim=1).mean()
        # The benchmarks' deformation, as L1 counts a weight on a bone that moves the vertex as its
        # neighbour does as much as one on a bone that moves it far: against the artist's weights on
        # the candidates, made whole (a vertex the artist weights to none of them has no aim).
        held = target.sum(dim=1, keepdim=True)
        aim = target / held.clamp_min(1e-6)
        moved = ((shares - aim)[..., None, None] * posed).sum(dim=1).norm(dim=-1).mean(dim=1)
        deformation = (moved * (held[:, 0] > 0)).mean()
        return l1 + DEFORMATION * deformation + PENALTY[second] * (corrections * real).square().mean()

    def validate(model: torch.nn.Module) -> dict[str, float]:
        shares = []
        for e in held_out:
            with torch.no_grad():
                corrections = model(torch.as_tensor(e["features"]), second).numpy()
            shares.append(candidate_shares(e["base"], e["real"], corrections))
        return {"held_out_l1": round(mean_l1(held_out, shares), 4)}

    return train(model, {"kind": "refiner", **model.config.to_dict()}, batch, validate, config, out, device,
                 objective, init)
