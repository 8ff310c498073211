"""Training the up scorer (orient.py) on upright models turned every way.

Every example is an upright surface sample: the artist rigs of a folder (all Y up) and procedural
models placed upright. A training batch turns each one about the vertical and mirrors it at random,
lays it on a random one of the six axes, and asks which of the six candidate views is upright.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.spatial.transform import Rotation

from rigcli.data.dataset import is_held_out
from rigcli.data.synth.draft import finish
from rigcli.data.synth.generate import FAMILIES
from rigcli.preprocess.orient import POINTS, UP_AXES, candidate_views, surface_sample, up_turn
from rigcli.preprocess.up_scorer import UpScorerConfig, model_config
from rigcli.preprocess.up_scorer_net import UpScorerNet, net_probabilities
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

# Surface points stored per example; each view reads a random `POINTS` of them.
STORED = 4 * POINTS
HELD_OUT_PERCENT = 10


def upright_clouds(folder: Path, synth: int, cache: Path) -> dict[str, np.ndarray]:
    """Upright `(STORED, 6)` samples by name: every `*.obj` under `folder` and `synth` procedural
    models (`synth_SEED`), read from `cache` or made and added there."""
    clouds = dict(np.load(cache)) if cache.exists() else {}
    for path in sorted(folder.glob("*.obj")):
        if path.stem not in clouds:
            mesh = trimesh.load(path, process=False, force="mesh")
            clouds[path.stem] = surface_sample(mesh.vertices, mesh.faces, STORED)
    names = list(FAMILIES)
    for seed in range(synth):
        if f"synth_{seed}" not in clouds:
            rng = np.random.default_rng(seed)
            sample = finish(FAMILIES[names[seed % len(names)]][0](rng), rng, seed, upright=1.0)
            clouds[f"synth_{seed}"] = surface_sample(sample.rig.mesh.vertices, sample.rig.mesh.faces, STORED)
    np.savez(cache, **clouds)
    return clouds


def laid(cloud: np.ndarray, up: int, rng: np.random.Generator) -> np.ndarray:
    """An upright cloud turned about the vertical, perhaps mirrored, then laid with its up on `UP_AXES[up]`."""
    turn = Rotation.from_euler("y", rng.uniform(0, 360), degrees=True).as_matrix()
    if rng.random() < 0.5:
        turn = turn @ np.diag([-1.0, 1.0, 1.0])
    turn = up_turn(UP_AXES[up]).T @ turn
    return np.hstack([cloud[:, :3] @ turn.T, cloud[:, 3:] @ turn.T])


def batches(clouds: list[np.ndarray]):
    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, torch.Tensor]:
        rng = np.random.default_rng(int(torch.randint(2**31, (1,), generator=generator)))
        ups = rng.integers(len(UP_AXES), size=size)
        views = []
        for index, up in zip(rng.integers(len(clouds), size=size), ups):
            cloud = clouds[index][rng.choice(STORED, POINTS, replace=False)]
            views.append(candidate_views(laid(cloud, up, rng))[:, 0])
        return torch.from_numpy(np.stack(views)), torch.from_numpy(ups)
    return batch


def accuracy(model: UpScorerNet, clouds: list[np.ndarray]) -> float:
    """Share of held-out clouds, each laid on every axis in turn, whose up axis the model finds."""
    rng = np.random.default_rng(0)
    right = total = 0
    for cloud in clouds:
        for up in range(len(UP_AXES)):
            right += int(net_probabilities(model, laid(cloud, up, rng)).argmax()) == up
            total += 1
    return right / total


def train_up_scorer(folder: Path, out: Path, config: TrainConfig, scorer: UpScorerConfig, synth: int,
                    device: str = "cpu", init: Path | None = None, exclude: tuple[str, ...] = ()) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    clouds = upright_clouds(folder, synth, out / "clouds.npz")
    clouds = {name: cloud for name, cloud in clouds.items() if not name.startswith(exclude)}
    held = [name for name in clouds if is_held_out(name, HELD_OUT_PERCENT)]
    kept = [clouds[name] for name in clouds if name not in held]
    log.info("%d upright examples to train on, %d held out", len(kept), len(held))
    torch.manual_seed(config.seed)
    model = UpScorerNet(scorer)
    held_clouds = [clouds[name][:POINTS] for name in held]  # stored points are in random order
    return train(model, model_config(scorer), batches(kept),
                 lambda m: {"accuracy": accuracy(m, held_clouds)}, config, out, device, init=init)
