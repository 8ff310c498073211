"""BVH motion capture: a joint hierarchy with rest offsets, then one line of channel values per frame.

Each joint's local transform is its offset, plus its position channels, and its rotation channels
composed in the order the file lists them (`Zrotation Yrotation Xrotation` is Rz Ry Rx, applied to
a child's offset). Angles are in degrees. The rest pose is every channel at zero.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rigcli.errors import InputError

AXES = "XYZ"
CHANNEL_NAMES = {f"{axis}{kind}" for axis in AXES for kind in ("position", "rotation")}


@dataclass(frozen=True)
class Motion:
    """A BVH clip: joints `names`, `parents` (-1 for the root), rest `offsets` `(J,3)` from their
    parents, each joint's channel names in file order, and `frames` `(F,C)` of all joints' channel
    values side by side, `frame_time` seconds apart; `name` is the file's, without its suffix."""

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frames: np.ndarray
    frame_time: float
    name: str = "motion"

    def rest_positions(self) -> np.ndarray:
        """`(J,3)` joint positions in the rest pose (all channels at zero)."""
        positions = np.zeros_like(self.offsets)
        for joint, parent in enumerate(self.parents):  # the file lists every parent before its children
            positions[joint] = self.offsets[joint] + (positions[parent] if parent >= 0 else 0.0)
        return positions

    def local_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Each joint's local rotation `(F,J,4)` (x, y, z, w quaternions) and translation `(F,J,3)`
        from its parent, frame by frame."""
        count, joints = len(self.frames), len(self.names)
        rotations = np.tile([0.0, 0.0, 0.0, 1.0], (count, joints, 1))
        translations = np.tile(self.offsets, (count, 1, 1))
        column = 0
        for joint, names in enumerate(self.channels):
            values = self.frames[:, column : column + len(names)]
            column += len(names)
            order = "".join(name[0] for name in names if name.endswith("rotation"))
            if order:
                angles = values[:, [i for i, name in enumerate(names) if name.endswith("rotation")]]
                # Upper-case (intrinsic) axes compose as the file lists them: R = R1 R2 R3.
                rotations[:, joint] = Rotation.from_euler(order, angles, degrees=True).as_quat()
            for i, name in enumerate(names):
                if name.endswith("position"):
                    translations[:, joint, AXES.index(name[0])] += values[:, i]
        return rotations, translations


def forward_kinematics(
    parents: np.ndarray, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World rotation matrices `(F,J,3,3)` and positions `(F,J,3)` from local quaternions `(F,J,4)`
    and translations `(F,J,3)`, parents listed before their children."""
    local = Rotation.from_quat(rotations.reshape(-1, 4)).as_matrix().reshape(*rotations.shape[:2], 3, 3)
    world, positions = np.empty_like(local), np.empty_like(translations)
    for joint, parent in enumerate(parents):
        if parent < 0:
            world[:, joint], positions[:, joint] = local[:, joint], translations[:, joint]
        else:
            world[:, joint] = world[:, parent] @ local[:, joint]
            turned = np.einsum("fab,fb->fa", world[:, parent], translations[:, joint])
            positions[:, joint] = positions[:, parent] + turned
    return world, positions


def read_bvh(path: str | os.PathLike) -> Motion:
    """The clip in the BVH file at `path`; `InputError` in one line saying what is wrong with it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as error:
        raise InputError(f"cannot read motion file {path}: {error.strerror or error}") from error
    try:
        return replace(parse_bvh(text), name=path.stem)
    except ValueError as error:
        raise InputError(f"{path}: not a usable BVH file: {error}") from None


def parse_bvh(text: str) -> Motion:
    """The clip in BVH `text`; `ValueError` saying what is malformed."""
    sections = re.split(r"^\s*MOTION\s*$", text, maxsplit=1, flags=re.MULTILINE)  # not a joint named MOTION1
    if len(sections) < 2:
        raise ValueError("no MOTION section")
    head, motion = sections
    tokens = head.split()
    if tokens[:1] != ["HIERARCHY"]:
        raise ValueError("it does not start with HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    stack: list[int] = []  # the joints whose braces are open; -1 for an End Site
    at = 1

    def take(what: str) -> str:
        nonlocal at
        if at >= len(tokens):
            raise ValueError(f"the hierarchy ends where {what} was expected")
        at += 1
        return tokens[at - 1]

    def expect(word: str) -> None:
        found = take(repr(word))
        if found != word:
            raise ValueError(f"expected {word!r}, found {found!r}")

    def numbers(count: int, what: str) -> list[float]:
        words = [take(what) for _ in range(count)]
        try:
            values = [float(word) for word in words]
        except ValueError:
            raise ValueError(f"{what} needs {count} numbers, found {' '.join(words)!r}") from None
        if not np.isfinite(values).all():
            raise ValueError(f"{what} is not finite")
        return values

    while at < len(tokens):
        word = take("a joint")
        if word in ("ROOT", "JOINT"):
            if (word == "ROOT" and names) or (word == "JOINT" and (not stack or stack[-1] < 0)):
                raise ValueError(f"a {word} where none can be (one ROOT, then JOINTs inside joints)")
            name = take("a joint name")
            expect("{")
            expect("OFFSET")
            offset = numbers(3, f"the OFFSET of {name}")
            expect("CHANNELS")
            try:
                count = int(take(f"the channel count of {name}"))
            except ValueError:
                raise ValueError(f"the channel count of {name} is not a number") from None
            names_here = tuple(take(f"a channel of {name}") for _ in range(max(count, 0)))
            unknown = [channel for channel in names_here if channel not in CHANNEL_NAMES]
            if count < 0 or unknown:
                raise ValueError(f"{name} has unknown channels {' '.join(unknown) or count}")
            parents.append(stack[-1] if stack else -1)
            names.append(name)
            offsets.append(offset)
            channels.append(names_here)
            stack.append(len(names) - 1)
        elif word == "End":
            expect("Site")
            expect("{")
            if not stack or stack[-1] < 0:
                raise ValueError("an End Site outside a joint")
            expect("OFFSET")
            numbers(3, "an End Site's OFFSET")
            stack.append(-1)
        elif word == "}":
            if not stack:
                raise ValueError("a '}' closes nothing")
            stack.pop()
            if not stack:
                break
        else:
            raise ValueError(f"unexpected {word!r} in the hierarchy")
    if not names:
        raise ValueError("the hierarchy has no ROOT joint")
    if stack or at < len(tokens):
        raise ValueError("the hierarchy's braces do not balance")

    words = motion.split()
    if words[:1] != ["Frames:"] or words[2:4] != ["Frame", "Time:"] or len(words) < 5:
        raise ValueError("the MOTION section lacks 'Frames: N' and 'Frame Time: T'")
    try:
        count, frame_time = int(words[1]), float(words[4])
        values = np.array(words[5:], np.float64)
    except ValueError as error:
        raise ValueError(f"the MOTION section holds a non-number ({error})") from None
    width = sum(len(c) for c in channels)
    if count < 1 or not frame_time > 0:
        raise ValueError(f"it needs at least one frame and a positive frame time, has {count} and {frame_time}")
    if len(values) != count * width:
        raise ValueError(f"{len(values)} numbers in the MOTION section, not {count} frames of {width} channels")
    if not np.isfinite(values).all():
        raise ValueError("a frame holds NaN or infinity")
    return Motion(tuple(names), np.array(parents, np.int64), np.array(offsets, np.float64), tuple(channels),
                  values.reshape(count, width), frame_time)
