"""Where a humanoid's main joints are, and whether it is a humanoid: the landmark finder that places
Mixamo's skeleton (template.py).

A small learned head over the joint selector's last hidden states (select.py), like the root finder
(root.py): per landmark a softmax over the curve joints, whose weighted mean plus a short offset
read from the joints it weighs is the landmark; and from the mean state, how likely the body is a
humanoid. A file may hold several such heads, trained apart from different seeds, whose landmarks
and likelihoods are averaged. The selector reads a body at any turn about the vertical, so it cannot tell the
character's left from its right: each left/right pair is found as two unordered slots, and the
sides are given afterwards in the mesh's frame, where a humanoid faces +Z with its left at +X (or
stands sideways, facing along X).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rigcli.errors import RigcliError
from rigcli.models import read_arrays, under
from rigcli.numpy_layers import Weights, gelu, linear
from rigcli.skeleton.frames import vertical_turns
from rigcli.skeleton.names import SIDES
from rigcli.skeleton.root import PointingConfig, pointed

if TYPE_CHECKING:
    from rigcli.skeleton.landmark_surface import SurfaceRefiner

CENTRE = ("Hips", "Spine2", "Neck", "Head")  # Spine2: the top of the chest, where the arms hang
LIMB = ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase")
# The landmarks in the head's order: the centre, then each limb joint's two slots, Left's first.
LANDMARKS = CENTRE + tuple(side + part for part in LIMB for side in SIDES)
PAIRS = np.arange(len(CENTRE), len(LANDMARKS)).reshape(-1, 2)


@dataclass
class LandmarkConfig(PointingConfig):
    """The landmark finder's: a body is a humanoid when its likelihood is at least `threshold`;
    `members`: how many heads, trained apart, the file averages (`ensemble`)."""

    threshold: float = 0.5
    members: int = 1


class LandmarkFinder:
    """The trained landmark finder as `rig` runs it: the mean of its heads' forward passes
    (`LandmarkHead`'s, train_landmarks.py) in numpy, and the `surface` stage that follows them, where the file has one."""

    def __init__(self, config: LandmarkConfig, heads: list[Weights], surface: SurfaceRefiner | None = None) -> None:
        self.config, self.heads, self.surface = config, heads, surface

    def positions(self, hidden: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """`(L,3)` the `LANDMARKS` of one curve skeleton, pairs in either order, from its joints'
        selector states `hidden` `(J,width)` and its joints `(J,3)`, in their frame."""
        found = [pointed(weights, hidden, joints, self.config.offset) for weights in self.heads]
        return np.mean([found[0], *(matched_pairs(landmarks, found[0]) for landmarks in found[1:])], axis=0)

    def humanoid(self, hidden: np.ndarray) -> float:
        """How likely the body whose curve joints' selector states are `hidden` `(J,width)` is a humanoid."""
        mean = hidden.mean(axis=0)
        logits = [linear(weights, "kind.2", gelu(linear(weights, "kind.0", mean)))[0] for weights in self.heads]
        return float(np.mean([1 / (1 + np.exp(-float(logit))) for logit in logits]))

    def positions_over_turns(self, hidden: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """`positions` averaged over the body read at several turns about the vertical: `hidden`
        `(T,J,width)` its curve joints' states at `vertical_turns(T)` (generate.turned_selector_states),
        `joints` `(J,3)` unturned. Each turn's landmarks are turned back, and its pairs' slots
        ordered alike (`aligned_pairs`), so that a pair averages side with side."""
        found = [self.positions(states, joints @ turn.T) @ turn for states, turn in zip(hidden, vertical_turns(len(hidden)))]
        return aligned_pairs(np.array(found)).mean(axis=0)

    def humanoid_over_turns(self, hidden: np.ndarray) -> float:
        """`humanoid` averaged over the body read at the turns of `hidden` `(T,J,width)`."""
        return float(np.mean([self.humanoid(states) for states in hidden]))


def matched_pairs(landmarks: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """`landmarks` `(L,3)` with each pair's two slots swapped where that puts them nearer `reference`'s."""
    landmarks = landmarks.copy()
    kept = np.linalg.norm(landmarks[PAIRS] - reference[PAIRS], axis=2).sum(axis=1)
    swapped = np.linalg.norm(landmarks[PAIRS[:, ::-1]] - reference[PAIRS], axis=2).sum(axis=1)
    landmarks[PAIRS[swapped < kept]] = landmarks[PAIRS[swapped < kept][:, ::-1]]
    return landmarks


def aligned_pairs(readings: np.ndarray) -> np.ndarray:
    """`readings` `(T,L,3)` of one body with each pair's two slots swapped where they lie apart
    against the way that pair's slots lie apart over all readings (their differences' principal
    axis): no one reading is the reference, so a turn read with its pair side by side decides nothing."""
    readings = readings.copy()
    for pair in PAIRS:
        apart = readings[:, pair[0]] - readings[:, pair[1]]
        axis = np.linalg.eigh(apart.T @ apart)[1][:, -1]
        swapped = np.flatnonzero(apart @ axis < 0)
        readings[swapped[:, None], pair] = readings[swapped[:, None], pair[::-1]]
    return readings


def left_axis(landmarks: np.ndarray) -> np.ndarray:
    """The mesh's axis towards the character's left, from its landmarks `(L,3)` (in the mesh's
    frame): +X where the pairs lie apart along X, as on a humanoid facing +Z; for one modelled
    facing along X (the pairs apart along Z), -Z where its toes point +X and +Z where they point -X."""
    left = level_axis(np.abs(landmarks[PAIRS[:, 0]] - landmarks[PAIRS[:, 1]]).sum(axis=0))  # +X or +Z: unordered pairs
    if left[2]:
        toes, ankles = (landmarks[PAIRS[LIMB.index(part)]].mean(axis=0) for part in ("ToeBase", "Foot"))
        left[2] = -1.0 if toes[0] >= ankles[0] else 1.0
    return left


def level_axis(across: np.ndarray) -> np.ndarray:
    """+X, -X, +Z or -Z, whichever the way `across` (Y up) lies nearest, X on a tie: the axis a
    humanoid's left is snapped to, as one faces +Z or stands sideways (retarget.rig_front too)."""
    axis = 0 if abs(across[0]) >= abs(across[2]) else 2
    snapped = np.zeros(3)
    snapped[axis] = 1.0 if across[axis] >= 0 else -1.0
    return snapped


def sided(landmarks: np.ndarray) -> np.ndarray:
    """`positions`' landmarks `(L,3)`, in the mesh's frame, each pair in `LANDMARKS`' order: the
    one on the character's left (`left_axis`) first."""
    landmarks = np.asarray(landmarks, np.float64).copy()
    left = left_axis(landmarks)
    for first, second in PAIRS:
        if landmarks[first] @ left < landmarks[second] @ left:
            landmarks[[first, second]] = landmarks[[second, first]]
    return landmarks


def mirrored_pairs(landmarks: np.ndarray) -> np.ndarray:
    """`landmarks` `(L,3)`, sided, with each pair made mirror images about the plane across
    `left_axis` through their middle: a template for a body standing symmetric, as Mixamo's rigs
    are, and each side's error shared with the other's."""
    landmarks = np.asarray(landmarks, np.float64).copy()
    left = left_axis(landmarks)
    middle = (landmarks[PAIRS] @ left).mean()
    half = (landmarks[PAIRS[:, 0]] - landmarks[PAIRS[:, 1]]) @ left / 2
    level = landmarks[PAIRS].mean(axis=1)
    level += (middle - level @ left)[:, None] * left  # each pair's middle, moved onto the plane
    for side, sign in enumerate((1, -1)):
        landmarks[PAIRS[:, side]] = level + sign * half[:, None] * left
    return landmarks


def load_landmark_finder(path: str | os.PathLike) -> LandmarkFinder:
    """The landmark finder of a checkpoint, as numpy (config inside; optimizer state ignored)."""
    from rigcli.skeleton.landmark_surface import SurfaceConfig, SurfaceRefiner  # which reads this module's landmarks

    weights, config = read_arrays(path, "landmarks")
    surface = config.pop("surface", None)
    if surface is not None:
        surface = SurfaceRefiner(SurfaceConfig(**surface), under(weights, "surface."))
    config = LandmarkConfig(**config)
    return LandmarkFinder(config, [member_weights(weights, member, config.members) for member in range(config.members)],
                          surface)


def member_weights(weights: Weights, member: int, members: int) -> Weights:
    """The weights of one of the `members` heads a file holds under `members.<member>.` (`ensemble`); a one-head file's as they are."""
    return weights if members == 1 else under(weights, f"members.{member}.")


def ensemble(states: list[dict]) -> dict:
    """One landmark checkpoint's state averaging the one-head landmark checkpoints' `states` (as
    `torch.save` wrote them; all of one config), each head's weights under `members.<i>.`."""
    configs = [{"members": 1, **state["model_config"]} for state in states]
    if any(config != configs[0] for config in configs) or configs[0].get("kind") != "landmarks" or configs[0]["members"] != 1:
        raise RigcliError("an ensemble is of one-head landmark checkpoints trained with one config")
    model = {f"members.{i}.{name}": tensor for i, state in enumerate(states) for name, tensor in state["model"].items()}
    return {"model": model, "model_config": {**configs[0], "members": len(states)}, "step": states[0]["step"]}
