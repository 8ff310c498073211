"""Training the landmark finder's surface stage (landmark_surface.py) on the artists' humanoids of a
folder (OBJ + RigNet `_rig.txt`, MANIFEST.tsv's category) and procedural ones.

Each body is its surface samples and its landmarks, as the landmark finder's training reads them
(train_landmarks.py `targets`), in the mesh's frame. A landmark starts at its joint moved at random
(as far as the first stage misses by, and a little turned about the vertical the axes it is read
along), and the loss is the distance from where the stage moves it to the joint, as a share of the
body's height. Half of each batch is the artists' bodies and half the procedural ones, whose
conventions (the hips above the legs' heads) are kept apart by a learned vector added to their
features, that `rig` never adds.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from rigcli.data.dataset import is_held_out
from rigcli.data.synth.draft import finish
from rigcli.errors import RigcliError
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.prepared import Prepared
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.landmark_surface import (BALLS, MOVED, ROLES, SurfaceConfig, body_axes, mesh_frame_points,
                                              moved_axes)
from rigcli.skeleton.landmarks import CENTRE
from rigcli.skeleton.train_landmarks import artist_landmark_joints, humanoid_names, landmarked_humanoids
from rigcli.skeleton.train_root import add_ball_encoders, padded_balls, pooled_balls
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

MISS = 0.05  # of the height: the most a start is moved from its joint along each axis, as a deviation
TURN = 0.15  # radians: the most the axes a start is read along are turned about the vertical


@dataclass
class Body:
    """A humanoid's surface points `(N,6)` as `rig` reads them (`mesh_frame_points`) and landmarks `(L,3)` (NaN where its rig has none)."""

    points: np.ndarray
    landmarks: np.ndarray
    procedural: bool
    name: str


class SurfaceHead(nn.Module):
    """Each landmark's move `(B,3)`, along its axes in near radii, from its balls' points."""

    def __init__(self, config: SurfaceConfig) -> None:
        super().__init__()
        self.config = config
        add_ball_encoders(self, config.width)
        self.role = nn.Embedding(len(ROLES), 16)
        features = len(BALLS) * config.width + 16 + 1
        self.out = nn.Sequential(nn.Linear(features, config.width), nn.GELU(), nn.Linear(config.width, 3))
        self.procedural = nn.Parameter(torch.zeros(features))

    def forward(self, points: torch.Tensor, mask: torch.Tensor, role: torch.Tensor, level: torch.Tensor,
                procedural: torch.Tensor | None = None) -> torch.Tensor:
        """`points` `(B,balls,count,6)` and `mask` `(B,balls,count)` False for padding; each
        landmark's `role` `(B,)`, height over the body's `level` `(B,)`, and `procedural` `(B,)` 1
        for a procedural body (none: an artist's)."""
        features = torch.cat([*pooled_balls(self, points, mask), self.role(role), level[:, None]], dim=1)
        if procedural is not None:
            features = features + procedural[:, None] * self.procedural
        return torch.tanh(self.out(features))


def body_of(mesh: Mesh, skeleton: Skeleton, name: str, procedural: bool, points: int) -> Body | None:
    """The `Body` of a humanoid rigged with `skeleton`, None when neither its names nor its shape give its landmarks."""
    joints = artist_landmark_joints(skeleton)
    if joints is None:
        return None
    landmarks = np.where((joints >= 0)[:, None], skeleton.joints[np.maximum(joints, 0)], np.nan)
    cloud, cube = Prepared(mesh).points(points, 0)
    return Body(mesh_frame_points(cloud, cube, points), landmarks, procedural, name)


def load_bodies(folder: Path, exclude: tuple[str, ...], synth: int, points: int, cache: Path) -> list[Body]:
    """The humanoids of `folder` (but those whose name starts with an `exclude` prefix) and `synth`
    procedural ones whose names give their landmarks, read from `cache` or made there."""
    if cache.exists():
        return torch.load(cache, weights_only=False)
    bodies = []
    for name in sorted(humanoid_names(folder)):
        if not name.startswith(exclude):
            mesh = load_mesh(folder / f"{name}.obj")
            bodies.append(body_of(mesh, read_rignet(folder / f"{name}_rig.txt", len(mesh.vertices))[0], name, False, points))
    for seed, draft, rng in landmarked_humanoids(synth):
        rig = finish(draft, rng, seed, upright=1.0).rig
        bodies.append(body_of(rig.mesh, rig.skeleton, f"synth_humanoid_{seed}", True, points))
    bodies = [body for body in bodies if body is not None]
    torch.save(bodies, cache)
    return bodies


def make_batch(bodies: list[Body], config: SurfaceConfig):
    """A function drawing `(points, mask, role, level, procedural, target)` batches: a landmark of a
    body, half the artists' and half procedural, started off its joint; `target` its move, in near radii."""
    groups = [group for group in ([b for b in bodies if not b.procedural], [b for b in bodies if b.procedural]) if group]
    known = {id(body): [m for m in MOVED if not np.isnan(body.landmarks[m[0]]).any()] for body in bodies}
    axes = {id(body): body_axes(np.where(np.isnan(body.landmarks), np.nanmean(body.landmarks, axis=0), body.landmarks))
            for body in bodies}

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        rng = np.random.default_rng(int(torch.randint(2**31, (1,), generator=generator)))
        rows = []
        for i in range(size):
            group = groups[i % len(groups)]
            body = group[rng.integers(len(group))]
            landmark, role, side = known[id(body)][rng.integers(len(known[id(body)]))]
            if role < len(CENTRE) and rng.random() < 0.5:
                side = 1  # a centre landmark reads the body either way round
            angle = rng.uniform(-TURN, TURN)
            turn = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
            along = moved_axes(axes[id(body)] @ turn.T, side)
            low, height = body.points[:, 1].min(), float(np.ptp(body.points[:, 1]))
            start = body.landmarks[landmark] + rng.normal(0, rng.uniform(0.1, 1.0) * MISS, 3) * height
            points, mask = padded_balls(body.points, start, along, [getattr(config, size) * height for size in BALLS],
                                        config.count, rng)
            target = (body.landmarks[landmark] - start) @ along.T / (config.near * height)
            rows.append((points, mask, role, (start[1] - low) / height, float(body.procedural), target))
        points, mask, role, level, procedural, target = zip(*rows)
        return (torch.as_tensor(np.stack(points)), torch.as_tensor(np.stack(mask)), torch.tensor(role),
                torch.tensor(level, dtype=torch.float32), torch.tensor(procedural),
                torch.as_tensor(np.stack(target), dtype=torch.float32))

    return batch


def surface_loss(model: SurfaceHead, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The mean distance from each moved landmark to its joint, as a share of the body's height."""
    points, mask, role, level, procedural, target = inputs
    return (model(points, mask, role, level, procedural) - target).norm(dim=-1).mean() * model.config.near


def validation(bodies: list[Body], config: SurfaceConfig):
    """The mean distance, as a share of the height, of the held-out bodies' landmarks from their
    joints, started off them as in training (the same starts each time), before and after the move."""
    draw = make_batch(bodies, config)
    inputs = draw(torch.Generator().manual_seed(0), 512) if bodies else None

    def validate(model: SurfaceHead) -> dict[str, float]:
        if inputs is None:
            return {}
        points, mask, role, level, procedural, target = (t.to(next(model.parameters()).device) for t in inputs)
        with torch.no_grad():
            moved = model(points, mask, role, level)
        return {"start": float(target.norm(dim=-1).mean() * config.near),
                "moved": float((moved - target).norm(dim=-1).mean() * config.near)}

    return validate


def train_landmark_surface(folder: Path, out: Path, model_config: SurfaceConfig, config: TrainConfig,
                           device: str = "cpu", validation_percent: int = 20, exclude: tuple[str, ...] = (),
                           init: Path | None = None, synth: int = 0) -> Path:
    """Train on the humanoids of `folder` but those whose name starts with an `exclude` prefix and
    the `validation_percent` held out as the selector's were, and on `synth` procedural humanoids;
    returns the last checkpoint."""
    out.mkdir(parents=True, exist_ok=True)
    bodies = load_bodies(folder, exclude, synth, model_config.points, out / "bodies.pt")
    training = [b for b in bodies if b.procedural or not is_held_out(b.name, validation_percent)]
    held_out = [b for b in bodies if not b.procedural and is_held_out(b.name, validation_percent)]
    if not training:
        raise RigcliError(f"no humanoid under {folder} has joint names or a shape that give its landmarks")
    log.info("%d humanoids to train on (%d procedural), %d held out", len(training),
             sum(b.procedural for b in training), len(held_out))
    torch.manual_seed(config.seed)
    return train(SurfaceHead(model_config), {"kind": "landmark_surface", **model_config.to_dict()},
                 make_batch(training, model_config), validation(held_out, model_config), config, out, device,
                 objective=surface_loss, init=init)
