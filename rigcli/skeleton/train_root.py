"""Training the root finder (root.py) on the artist rigs of a folder (OBJ + RigNet `_rig.txt`).

Each rig is a `RigExample` (examples.py), cached in the run folder, its states read with its curve
skeleton's `joint_structure` (its bones, cached beside it); its target is the artist's joint an
animator moves the body by (`animator_root`). The loss is the distance from the predicted root to
that joint as a share of the mesh's bounding-box diagonal, plus a soft count of the roots beyond
5% of it, the measure the root is scored by.

The surface stage (`RootSurfaceHead`) trains after it, on the selector's cloud of each rig (cached
beside the examples) round a start: where a root finder trained on the other folds of the training
rigs puts the rig's root, at one of its turns, moved at random a little; or, for some, the
animator's root moved at random. Its loss is the root finder's.
"""

from __future__ import annotations

import dataclasses
import logging
import zlib
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from rigcli.errors import RigcliError
from rigcli.io.mesh import load_mesh
from rigcli.preprocess.prepared import Prepared
from rigcli.models import read_checkpoint
from rigcli.skeleton.examples import TURNS, RigExample, held_out_split, load_rig_examples
from rigcli.skeleton.frames import to_paper_frame, vertical_turns
from rigcli.skeleton.geometric import RESOLUTION, geometric_skeleton
from rigcli.skeleton.landmark_surface import BALLS, ball
from rigcli.skeleton.root import MIRRORS, STRUCTURE, PointingConfig, RootConfig, RootSurfaceConfig, curve_axes, joint_structure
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
    return scored((model(hidden, joints, mask) - target).norm(dim=-1) * per_diagonal)


def scored(distances: torch.Tensor) -> torch.Tensor:
    """`root_loss` of roots `distances` `(B,)` from the animator's, as shares of the diagonal."""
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


# The surface stage's starts: the share of them at the animator's root (moved by up to `MISS` of the
# unit cube per axis, as a deviation), the rest at the fold's root finder's (moved by up to `JITTER`);
# and how far (radians) the axes they are read along are turned about the vertical.
AT_TARGET, MISS, JITTER, TURN = 0.25, 0.05, 0.02, 0.15
FOLDS = 4
# The root finder's own training (weights/README.md), for each fold's.
FOLD_TRAINING = TrainConfig(steps=1500, learning_rate=1e-3, warmup_steps=100, batch_size=32,
                            validate_every=10**9, checkpoint_every=10**9)


def add_ball_encoders(module: nn.Module, width: int) -> None:
    """One point MLP a ball (`BALLS`) on `module`, each point's 6 numbers to `width` features."""
    for size in BALLS:
        module.add_module(size, nn.Sequential(nn.Linear(6, 32), nn.GELU(), nn.Linear(32, width), nn.GELU()))


def pooled_balls(module: nn.Module, points: torch.Tensor, mask: torch.Tensor) -> list[torch.Tensor]:
    """Each ball's points `(B,balls,count,6)` through its MLP on `module`, max-pooled over those `mask`
    keeps `(B,balls,count)`; zeros for a ball with none."""
    pooled = []
    for i, size in enumerate(BALLS):
        features = getattr(module, size)(points[:, i]).masked_fill(~mask[:, i, :, None], -torch.inf).amax(dim=1)
        pooled.append(torch.where(mask[:, i].any(dim=1, keepdim=True), features, torch.zeros_like(features)))
    return pooled


def padded_balls(points: np.ndarray, centre: np.ndarray, axes: np.ndarray, radii: list[float], count: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """`(balls,count,6)` the `ball`s of `points` `(N,6)` of `radii` (one a ball of `BALLS`) round
    `centre` read along `axes`, padded to `count`, and their mask: a surface stage's training input."""
    padded, mask = np.zeros((len(BALLS), count, 6), np.float32), np.zeros((len(BALLS), count), bool)
    for i, radius in enumerate(radii):
        found = ball(points, centre, axes, radius, count, rng)
        padded[i, : len(found)], mask[i, : len(found)] = found, True
    return padded, mask


class RootSurfaceHead(nn.Module):
    """The root's move `(B,3)`, along the axes its balls were read along (root.py `RootSurface`)."""

    def __init__(self, config: RootSurfaceConfig) -> None:
        super().__init__()
        self.config = config
        add_ball_encoders(self, config.width)
        self.out = nn.Sequential(nn.Linear(len(BALLS) * config.width, config.width), nn.GELU(), nn.Linear(config.width, 3))

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """`points` `(B,balls,count,6)` and `mask` `(B,balls,count)` False for padding."""
        return self.config.reach * torch.tanh(self.out(torch.cat(pooled_balls(self, points, mask), dim=1)))


def selector_clouds(folder: Path, examples: list[RigExample], count: int, cache: Path) -> dict[str, np.ndarray]:
    """The cloud `(count,6)` the selector read of each example's mesh, in its frame (examples.py),
    read from `cache` or made and added there."""
    clouds = torch.load(cache, weights_only=False) if cache.exists() else {}
    missing = [e.name for e in examples if e.name not in clouds]
    for name in missing:
        cloud = to_paper_frame(Prepared(load_mesh(folder / f"{name}.obj")).points(count, 0)[0])
        cloud[:, :3] -= cloud[:, :3].mean(axis=0)
        clouds[name] = cloud.astype(np.float32)
    if missing:
        torch.save(clouds, cache)
    return clouds


def found_roots(model: RootHead, examples: list[RigExample]) -> dict[str, np.ndarray]:
    """`(TURNS,3)` the root `model` finds of each example at each of its turns, turned back to the first."""
    with torch.no_grad():
        return {e.name: np.einsum("tc,tcd->td", model(*pad([list(e.hidden), list(e.joints)])).double().numpy(),
                                  np.array(vertical_turns(TURNS))) for e in examples}


def fold_starts(examples: list[RigExample], config: RootConfig, out: Path, device: str) -> dict[str, np.ndarray]:
    """`found_roots` of each example by a root finder of `config` trained on the other `FOLDS` - 1 folds, in `out`."""
    fold = {e.name: zlib.crc32(e.name.encode()) % FOLDS for e in examples}
    starts = {}
    for k in range(FOLDS):
        torch.manual_seed(k)
        model = RootHead(config)
        train(model, {"kind": "root", **config.to_dict()}, make_batch([e for e in examples if fold[e.name] != k]),
              lambda _: {}, dataclasses.replace(FOLD_TRAINING, seed=k), out / f"fold{k}", device, objective=root_loss)
        starts.update(found_roots(model.cpu().eval(), [e for e in examples if fold[e.name] == k]))
    return starts


def make_surface_batch(examples: list[RigExample], clouds: dict[str, np.ndarray], starts: dict[str, np.ndarray],
                       config: RootSurfaceConfig):
    """A function drawing `(points, mask, target, per_diagonal)` batches: a rig's balls round a start
    (`AT_TARGET`), along its curve's axes turned and mirrored at random; `target` the move to its root along them."""
    axes = {e.name: curve_axes(e.joints[0].astype(np.float64)) for e in examples}

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        rng = np.random.default_rng(int(torch.randint(2**31, (1,), generator=generator)))
        rows = []
        for _ in range(size):
            example = examples[rng.integers(len(examples))]
            target = example.artist[0, example.root].astype(np.float64)
            if rng.random() < AT_TARGET:
                start = target + rng.normal(0, rng.uniform(0.1, 1.0) * MISS, 3)
            else:
                start = starts[example.name][rng.integers(TURNS)] + rng.normal(0, rng.uniform(0, 1.0) * JITTER, 3)
            angle = rng.uniform(-TURN, TURN)
            turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
            along = (axes[example.name] @ turn.T) * MIRRORS[rng.integers(len(MIRRORS))][:, None]
            points, mask = padded_balls(clouds[example.name], start, along, [getattr(config, size) for size in BALLS],
                                        config.count, rng)
            rows.append((points, mask, (target - start) @ along.T, example.per_diagonal))
        points, mask, target, per_diagonal = zip(*rows)
        return (torch.as_tensor(np.stack(points)), torch.as_tensor(np.stack(mask)),
                torch.as_tensor(np.stack(target), dtype=torch.float32), torch.tensor(per_diagonal, dtype=torch.float32))

    return batch


def surface_loss(model: RootSurfaceHead, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """`root_loss` of the moved starts."""
    points, mask, target, per_diagonal = inputs
    return scored((model(points, mask) - target).norm(dim=-1) * per_diagonal)


def surface_validation(examples: list[RigExample], clouds: dict[str, np.ndarray], starts: dict[str, np.ndarray]):
    """The held-out roots as `rig` finds them (the root finder's at the first turn, moved by the
    stage read the four ways round), before and after the move."""
    from rigcli.skeleton.root import RootSurface

    def validate(model: RootSurfaceHead) -> dict[str, float]:
        stage = RootSurface(model.config, {name: t.detach().cpu().numpy() for name, t in model.state_dict().items()})
        before, after = (np.array([np.linalg.norm(root - e.artist[0, e.root]) * e.per_diagonal
                                   for e, root in zip(examples, roots)]) for roots in (
            [starts[e.name][0] for e in examples],
            [stage.moved(starts[e.name][0], clouds[e.name], e.joints[0].astype(np.float64)) for e in examples]))
        return {"root": float(after.mean()), "near": int((after <= NEAR).sum()),
                "before": float(before.mean()), "near_before": int((before <= NEAR).sum()), "of": len(examples)}

    return validate


def load_root_head(path: Path) -> RootHead:
    """The root finder of a checkpoint as a torch module (a shipped file's surface stage left out)."""
    weights, config = read_checkpoint(path, "root")
    config.pop("surface", None)
    model = RootHead(RootConfig(**config))
    model.load_state_dict({name: tensor for name, tensor in weights.items() if not name.startswith("surface.")})
    return model.eval()


def train_root_surface(folder: Path, selector: Selector, root: Path, out: Path, model_config: RootSurfaceConfig,
                       config: TrainConfig, device: str = "cpu", validation_percent: int = 20,
                       exclude: tuple[str, ...] = (), init: Path | None = None) -> Path:
    """Train the surface stage of the root finder `root` on the rigs of `folder` as `train_root`
    does (its examples and curve bones cached in `out` too); returns the last checkpoint."""
    out.mkdir(parents=True, exist_ok=True)
    examples = load_rig_examples(selector, folder, exclude, out / "examples.pt")
    bones = curve_bones(folder, examples, out / "bones.pt")
    clouds = selector_clouds(folder, examples, selector.config.points, out / "clouds.pt")
    training, held_out = held_out_split([with_structure(e, bones[e.name]) for e in examples], validation_percent)
    if not training:
        raise RigcliError(f"no usable artist rigs under {folder}")
    finder = load_root_head(root)
    log.info("%d rigs to train on, %d held out; each fold's root finder first", len(training), len(held_out))
    starts = {**fold_starts(training, finder.config, out, device), **found_roots(finder, held_out)}
    torch.manual_seed(config.seed)
    return train(RootSurfaceHead(model_config), {"kind": "root_surface", **model_config.to_dict()},
                 make_surface_batch(training, clouds, starts, model_config), surface_validation(held_out, clouds, starts),
                 config, out, device, objective=surface_loss, init=init)
