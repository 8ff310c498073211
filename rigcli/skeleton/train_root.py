"""Training the root finder (root.py) on the artist rigs of a folder (OBJ + RigNet `_rig.txt`).

Each rig is a `RigExample` (examples.py), cached in the run folder, its states read with its curve
skeleton's `joint_structure` (its bones, cached beside it); its target is the artist's joint an
animator moves the body by (`animator_root`). The loss is the distance from the predicted root to
that joint as a share of the mesh's bounding-box diagonal, plus a soft count of the roots beyond
5% of it, the measure the root is scored by.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from rigcli.errors import RigcliError
from rigcli.io.mesh import load_mesh
from rigcli.preprocess.prepared import Prepared
from rigcli.skeleton.examples import TURNS, RigExample, held_out_split, load_rig_examples
from rigcli.skeleton.geometric import RESOLUTION, geometric_skeleton
from rigcli.skeleton.root import STRUCTURE, PointingConfig, RootConfig, joint_structure
from rigcli.skeleton.select import Selector
from rigcli.skeleton.selector_net import pad
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

# A root within this share of the diagonal of the animator's counts as right (benchmarks/skeleton.py).
NEAR = 0.05
# How soft the count of roots beyond NEAR is, and how much it weighs beside the mean distance.
SOFTNESS, MISSES = 0.01, 0.5


class PointingHead(nn.Module):
    """`count` points over each curve skeleton (root.py `pointed`, which `rig` runs): for each, a
    softmax over the joints scored from their selector states, whose weighted mean, plus an offset
    of at most `config.offset` per axis read from the weighted mean state alone, is the point. Each
    state may carry `features` more values (the root finder's `joint_structure`)."""

    def __init__(self, config: PointingConfig, count: int, features: int = 0) -> None:
        super().__init__()
        self.config, self.count = config, count
        width = config.width + features
        self.score = nn.Sequential(nn.Linear(width, config.hidden), nn.GELU(), nn.Linear(config.hidden, count))
        self.offset = nn.Sequential(nn.Linear(width, config.hidden), nn.GELU(), nn.Linear(config.hidden, 3 * count))

    def points(self, hidden: torch.Tensor, joints: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """`(B,count,3)` from `hidden` `(B,J,width)`, `joints` `(B,J,3)`, `mask` `(B,J)` False for padding."""
        scores = self.score(hidden).masked_fill(~mask[..., None], -torch.inf)
        shares = torch.softmax(scores, dim=1)  # (B,J,count): over the joints
        pooled = torch.einsum("bjl,bjc->blc", shares, hidden)
        last = self.offset[2]
        offsets = torch.einsum("blh,lch->blc", self.offset[1](self.offset[0](pooled)), last.weight.view(self.count, 3, -1))
        offsets = offsets + last.bias.view(self.count, 3)  # each point's offset from its own pooled state only
        return torch.einsum("bjl,bjc->blc", shares, joints) + self.config.offset * torch.tanh(offsets)


class RootHead(PointingHead):
    """The root `(B,3)` of each curve skeleton from its joints' selector states with their
    `joint_structure` (`with_structure`), and their positions."""

    def __init__(self, config: RootConfig) -> None:
        super().__init__(config, 1, STRUCTURE)

    def forward(self, hidden: torch.Tensor, joints: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """`hidden` `(B,J,width+STRUCTURE)`, `joints` `(B,J,3)`, `mask` `(B,J)` False for padding."""
        return self.points(hidden, joints, mask)[:, 0]


def with_structure(example: RigExample, bones: np.ndarray) -> RigExample:
    """`example` whose states carry its curve joints' `joint_structure`, the curve's `bones` `(B,2)`
    (the same at every turn about the vertical)."""
    structure = joint_structure(example.joints[0], bones)
    hidden = np.concatenate([example.hidden, np.broadcast_to(structure, (len(example.hidden), *structure.shape))], axis=-1)
    return dataclasses.replace(example, hidden=hidden.astype(np.float32))


def curve_bones(folder: Path, examples: list[RigExample], cache: Path) -> dict[str, np.ndarray]:
    """The bones `(B,2)` of each example's curve skeleton (its joints', examples.py), read from
    `cache` or made and added there; cached bones of another joint count are made again."""
    bones = torch.load(cache, weights_only=False) if cache.exists() else {}
    missing = [e.name for e in examples if len(bones.get(e.name, ())) != e.joints.shape[1] - 1]
    for name in missing:
        prepared = Prepared(load_mesh(folder / f"{name}.obj"))
        mesh = prepared.mesh
        bones[name] = geometric_skeleton(mesh.vertices, mesh.faces, solid=prepared.solid(RESOLUTION)).bones
    if missing:
        torch.save(bones, cache)
    return bones


def make_batch(examples: list[RigExample]):
    """A function drawing `(hidden, joints, target, per_diagonal, mask)` batches, each rig at one of its turns."""

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        chosen = torch.randint(len(examples), (size,), generator=generator).tolist()
        turns = torch.randint(TURNS, (size,), generator=generator).tolist()
        picked = [(examples[i], t) for i, t in zip(chosen, turns)]
        hidden, joints, mask = pad([[e.hidden[t] for e, t in picked], [e.joints[t] for e, t in picked]])
        target = torch.as_tensor(np.array([e.artist[t, e.root] for e, t in picked]))
        return hidden, joints, target, torch.tensor([e.per_diagonal for e, _ in picked]), mask

    return batch


def root_loss(model: RootHead, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The mean distance from each predicted root to the animator's, as a share of the diagonal, plus
    the share of roots farther than `NEAR`, softened over `SOFTNESS`: the score itself, which the
    distance alone trades for a root between two likely places."""
    hidden, joints, target, per_diagonal, mask = inputs
    distances = (model(hidden, joints, mask) - target).norm(dim=-1) * per_diagonal
    return distances.mean() + MISSES * torch.sigmoid((distances - NEAR) / SOFTNESS).mean()


def root_distances(model: RootHead, examples: list[RigExample]) -> np.ndarray:
    """`(E,)` each example's distance, unturned, from the predicted root to the animator's, as a share of the diagonal."""
    device = next(model.parameters()).device
    with torch.no_grad():
        found = [model(*(t.to(device) for t in pad([[e.hidden[0]], [e.joints[0]]])))[0].cpu().numpy() for e in examples]
    return np.array([np.linalg.norm(f - e.artist[0, e.root]) * e.per_diagonal for f, e in zip(found, examples)])


def validation(examples: list[RigExample]):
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
    examples = load_rig_examples(selector, folder, exclude, out / "examples.pt")
    bones = curve_bones(folder, examples, out / "bones.pt")
    examples = [with_structure(e, bones[e.name]) for e in examples]
    training, held_out = held_out_split(examples, validation_percent)
    if not training:
        raise RigcliError(f"no usable artist rigs under {folder}")
    log.info("%d rigs to train on, %d held out", len(training), len(held_out))
    torch.manual_seed(config.seed)
    return train(RootHead(model_config), {"kind": "root", **model_config.to_dict()}, make_batch(training),
                 validation(held_out), config, out, device, objective=root_loss, init=init)
