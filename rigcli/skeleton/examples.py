"""Artist rigs as the learned skeleton heads see them: each rig's curve skeleton, its joints' states
in the frozen joint selector, and the artist's skeleton in the same frame, at `TURNS` turns about
the vertical (the selector's states change as a body turns). The heads over the selector's states
(root.py, and any other) train on these; making them is the slow part, so they are cached.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rigcli.data.dataset import is_held_out
from rigcli.errors import RigcliError
from rigcli.eval.skeleton import animator_root
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.prepared import Prepared
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import to_paper_frame, vertical_turns
from rigcli.skeleton.generate import selector_inputs
from rigcli.skeleton.geometric import RESOLUTION
from rigcli.skeleton.select import Selector, joint_inputs, turned_inputs

log = logging.getLogger("rigcli")

TURNS = 8
# What a cached example holds and how (the root's rule among it): bump it when that changes, so
# that caches made before are made again rather than trained on.
FORMAT = 2


@dataclass(frozen=True)
class RigExample:
    """One rig at `TURNS` turns, every position about the centroid of the cloud the selector read,
    in the paper's frame: the curve joints' selector states `(T,J,width)` and positions `(T,J,3)`;
    the artist's joints `(T,K,3)`, parents `(K,)` (-1 at the root) and names; `root`, the artist's
    joint an animator moves the body by (`animator_root`); and `per_diagonal`, which turns a distance
    there into a share of the mesh's bounding-box diagonal."""

    hidden: np.ndarray
    joints: np.ndarray
    artist: np.ndarray
    parents: np.ndarray
    names: tuple[str, ...]
    root: int
    per_diagonal: float
    name: str


def rig_example(selector: Selector, folder: Path, name: str) -> RigExample:
    """The rig `name` of `folder` as the pipeline would see it (rigcli.pipeline.Rigger)."""
    mesh = load_mesh(folder / f"{name}.obj")
    truth, weights = read_rignet(folder / f"{name}_rig.txt", len(mesh.vertices))
    return example_of(selector, mesh, truth, weights, name)


def example_of(selector: Selector, mesh: Mesh, truth: Skeleton, weights: np.ndarray, name: str) -> RigExample:
    """The rig of `mesh` to the artist's skeleton `truth` with skinning `weights` `(V,K)` as the pipeline would see it."""
    prepared = Prepared(mesh)
    points = prepared.points(selector.config.points, 0)
    cloud, curve, cube = selector_inputs(prepared.mesh, selector.config.points, 0, points, prepared.solid(RESOLUTION))
    positions, patches, features = joint_inputs(selector, curve, cloud)
    centroid = curve.joints[0] - positions[0]  # of the cloud the selector read
    artist = to_paper_frame(cube.apply(truth.joints)) - centroid
    hidden, joints, artists = [], [], []
    for turn in vertical_turns(TURNS):
        hidden.append(selector.hidden(*turned_inputs(positions, patches, features, turn)))
        joints.append(positions @ turn.T)
        artists.append(artist @ turn.T)
    diagonal = np.linalg.norm(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0))
    return RigExample(np.array(hidden), np.array(joints, np.float32), np.array(artists, np.float32),
                      np.asarray(truth.parents), tuple(truth.names), animator_root(truth, weights, mesh.vertices),
                      1 / (cube.scale * diagonal), name)


def load_rig_examples(selector: Selector, folder: Path, exclude: tuple[str, ...], cache: Path) -> list[RigExample]:
    """Every rig of `folder` but those whose name starts with an `exclude` prefix, read from `cache`
    or made and added there; a rig that cannot be read is left out with a warning. A cache made by
    another selector trunk or `FORMAT` is made again."""
    key = {"format": FORMAT, "selector": selector.digest()}
    saved = torch.load(cache, weights_only=False) if cache.exists() else {}
    examples = saved["examples"] if saved.get("key") == key else {}
    if saved and not examples:
        log.warning("%s was made by another selector or rigcli: making its examples again", cache)
    names = [path.name[: -len("_rig.txt")] for path in sorted(folder.glob("*_rig.txt"))]
    missing = [name for name in names if name not in examples and not name.startswith(exclude)]
    for count, name in enumerate(missing):
        try:
            examples[name] = rig_example(selector, folder, name)
        except RigcliError as error:
            log.warning("left out %s: %s", name, error)
        if count % 50 == 49:
            log.info("made %d of %d examples", count + 1, len(missing))
            torch.save({"key": key, "examples": examples}, cache)  # a long build resumes where it stopped
    if missing:
        torch.save({"key": key, "examples": examples}, cache)
    return [examples[name] for name in names if name in examples and not name.startswith(exclude)]


def held_out_split(examples: list[RigExample], percent: int) -> tuple[list[RigExample], list[RigExample]]:
    """`examples` to train on, and those held out as the selector's training held its rigs out
    (`is_held_out` at `percent`)."""
    return ([e for e in examples if not is_held_out(e.name, percent)],
            [e for e in examples if is_held_out(e.name, percent)])
