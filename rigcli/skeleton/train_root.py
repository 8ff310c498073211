"""Training the root finder (root.py) on the artist rigs of a folder (OBJ + RigNet `_rig.txt`).

Each rig becomes its curve skeleton's joints and their hidden states in the frozen joint selector,
at `TURNS` turns about the vertical, and the joint an animator moves it by (`animator_root`). The
loss is the distance from the predicted root to that joint as a share of the mesh's bounding-box
diagonal, the measure the root is scored by. The examples are cached in the run folder.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from rigcli.data.dataset import is_held_out
from rigcli.errors import RigcliError
from rigcli.eval.skeleton import animator_root
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import read_checkpoint
from rigcli.preprocess.prepared import Prepared
from rigcli.skeleton.frames import to_paper_frame, turn_about_vertical
from rigcli.skeleton.generate import selector_inputs
from rigcli.skeleton.geometric import RESOLUTION
from rigcli.skeleton.root import RootConfig
from rigcli.skeleton.select import Selector, joint_inputs
from rigcli.skeleton.selector_net import pad
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

# Turns of each rig about the vertical, evenly spaced: the selector's states change as a body turns.
TURNS = 8
# A root within this share of the diagonal of the animator's counts as right (benchmarks/skeleton.py).
NEAR = 0.05


class RootHead(nn.Module):
    """The root `(B,3)` of each curve skeleton from its joints' selector states and positions."""

    def __init__(self, config: RootConfig) -> None:
        super().__init__()
        self.config = config
        self.score = nn.Sequential(nn.Linear(config.width, config.hidden), nn.GELU(), nn.Linear(config.hidden, 1))
        self.offset = nn.Sequential(nn.Linear(config.width, config.hidden), nn.GELU(), nn.Linear(config.hidden, 3))

    def forward(self, hidden: torch.Tensor, joints: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """`hidden` `(B,J,width)`, `joints` `(B,J,3)`, `mask` `(B,J)` False for padding."""
        shares = torch.softmax(self.score(hidden)[..., 0].masked_fill(~mask, -torch.inf), dim=-1)
        pooled = torch.einsum("bj,bjc->bc", shares, hidden)
        return torch.einsum("bj,bjc->bc", shares, joints) + self.config.offset * torch.tanh(self.offset(pooled))


@dataclass(frozen=True)
class RootExample:
    """One rig at `TURNS` turns: its curve joints' selector states `(T,J,width)` and positions
    about the cloud's centroid `(T,J,3)`, the animator's root `(T,3)` in the same frame, and
    `per_diagonal`, which turns a distance there into a share of the mesh's diagonal."""

    hidden: np.ndarray
    joints: np.ndarray
    target: np.ndarray
    per_diagonal: float
    name: str


def root_example(selector: Selector, folder: Path, name: str) -> RootExample:
    """The rig `name` of `folder` as the pipeline would see it (rigcli.pipeline.Rigger)."""
    mesh = load_mesh(folder / f"{name}.obj")
    truth, weights = read_rignet(folder / f"{name}_rig.txt", len(mesh.vertices))
    prepared = Prepared(mesh)
    points = prepared.points(selector.config.points, 0)
    cloud, curve, cube = selector_inputs(prepared.mesh, selector.config.points, 0, points, prepared.solid(RESOLUTION))
    positions, patches, features = joint_inputs(selector, curve, cloud)
    centroid = curve.joints[0] - positions[0]  # of the cloud the selector read
    target = to_paper_frame(cube.apply(truth.joints[animator_root(truth, weights, mesh.vertices)])) - centroid
    hidden, joints, targets = [], [], []
    for turn in (turn_about_vertical(360 * k / TURNS) for k in range(TURNS)):
        turned = (patches.reshape(len(patches), -1, 3) @ turn.T).reshape(patches.shape)
        hidden.append(selector.hidden(positions @ turn.T, turned, features))
        joints.append(positions @ turn.T)
        targets.append(turn @ target)
    diagonal = np.linalg.norm(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0))
    return RootExample(np.array(hidden), np.array(joints, np.float32), np.array(targets, np.float32),
                       1 / (cube.scale * diagonal), name)


def load_root_examples(selector: Selector, folder: Path, exclude: tuple[str, ...], cache: Path) -> list[RootExample]:
    """Every rig of `folder` but those whose name starts with an `exclude` prefix, read from `cache`
    or made and added there; a rig that cannot be read is left out with a warning."""
    examples = torch.load(cache, weights_only=False) if cache.exists() else {}
    names = [path.name[: -len("_rig.txt")] for path in sorted(folder.glob("*_rig.txt"))]
    missing = [name for name in names if name not in examples and not name.startswith(exclude)]
    for count, name in enumerate(missing):
        try:
            examples[name] = root_example(selector, folder, name)
        except RigcliError as error:
            log.warning("left out %s: %s", name, error)
        if count % 50 == 49:
            log.info("made %d of %d examples", count + 1, len(missing))
    if missing:
        torch.save(examples, cache)
    return [examples[name] for name in names if name in examples and not name.startswith(exclude)]


def make_batch(examples: list[RootExample]):
    """A function drawing `(hidden, joints, target, per_diagonal, mask)` batches, each rig at one of its turns."""

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        chosen = torch.randint(len(examples), (size,), generator=generator).tolist()
        turns = torch.randint(TURNS, (size,), generator=generator).tolist()
        picked = [(examples[i], t) for i, t in zip(chosen, turns)]
        hidden, joints, mask = pad([[e.hidden[t] for e, t in picked], [e.joints[t] for e, t in picked]])
        target = torch.as_tensor(np.array([e.target[t] for e, t in picked]))
        return hidden, joints, target, torch.tensor([e.per_diagonal for e, _ in picked]), mask

    return batch


def root_loss(model: RootHead, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The mean distance from each predicted root to the animator's, as a share of the diagonal."""
    hidden, joints, target, per_diagonal, mask = inputs
    return ((model(hidden, joints, mask) - target).norm(dim=-1) * per_diagonal).mean()


def root_distances(model: RootHead, examples: list[RootExample]) -> np.ndarray:
    """`(E,)` each example's distance, unturned, from the predicted root to the animator's, as a share of the diagonal."""
    device = next(model.parameters()).device
    with torch.no_grad():
        found = [model(*(t.to(device) for t in pad([[e.hidden[0]], [e.joints[0]]])))[0].cpu().numpy() for e in examples]
    return np.array([np.linalg.norm(f - e.target[0]) * e.per_diagonal for f, e in zip(found, examples)])


def validation(examples: list[RootExample]):
    def validate(model: RootHead) -> dict[str, float]:
        distances = root_distances(model, examples)
        return {"root": float(distances.mean()), "near": int((distances <= NEAR).sum()), "of": len(distances)}

    return validate


def train_root(folder: Path, selector: Selector, out: Path, model_config: RootConfig, config: TrainConfig,
               device: str = "cpu", validation_percent: int = 20, exclude: tuple[str, ...] = (),
               init: Path | None = None) -> Path:
    """Train on the rigs of `folder` but those whose name starts with an `exclude` prefix and the
    `validation_percent` held out as the selector's were; returns the last checkpoint."""
    out.mkdir(parents=True, exist_ok=True)
    examples = load_root_examples(selector, folder, exclude, out / "examples.pt")
    held_out = [e for e in examples if is_held_out(e.name, validation_percent)]
    training = [e for e in examples if not is_held_out(e.name, validation_percent)]
    if not training:
        raise RigcliError(f"no usable artist rigs under {folder}")
    log.info("%d rigs to train on, %d held out", len(training), len(held_out))
    torch.manual_seed(config.seed)
    return train(RootHead(model_config), {"kind": "root", **model_config.to_dict()}, make_batch(training),
                 validation(held_out), config, out, device, objective=root_loss, init=init)


def load_root_head(path: str | os.PathLike) -> RootHead:
    """The root finder of a checkpoint as a torch module."""
    weights, config = read_checkpoint(path, "root")
    model = RootHead(RootConfig(**config))
    model.load_state_dict(weights)
    return model.eval()
