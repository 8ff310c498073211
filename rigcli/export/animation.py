"""Animation clips the writers carry, and a demo clip for any skeleton: every joint sways to and
fro, a wave running down each chain, so a rig dropped into a viewer shows at once which joint moves
what."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rigcli.rig import Skeleton, breadth_first

DURATION = 2.0  # seconds; the clip loops
KEYFRAMES = 25  # the last equals the first, so the loop has no seam
AMPLITUDE = np.radians(20.0)  # each joint's swing either way: plainly visible, yet never a contortion
LAG = np.pi / 4  # phase by which each joint follows its parent
DEMO_FPS = 24.0  # the demo clip's keys fall on frames at this rate


@dataclass(frozen=True)
class Clip:
    """An animation of a skeleton: at `times` `(K,)` seconds, each joint's local rotation `(K,J,4)`
    (x, y, z, w quaternions) in the rest frame's axes (which the writers' joint nodes keep) and, when
    it moves, its translation from its parent `(K,J,3)`; its keys fall on frames at `fps`."""

    name: str
    times: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray | None = None
    fps: float = DEMO_FPS

    def rotating(self) -> np.ndarray:
        """The joints that turn in some key."""
        return np.flatnonzero(np.abs(self.rotations[..., :3]).max(axis=(0, 2)) > 0)

    def translating(self, skeleton: Skeleton) -> np.ndarray:
        """The joints that leave their rest offset from their parent in some key."""
        if self.translations is None:
            return np.zeros(0, np.int64)
        offsets = skeleton.joints - np.where((skeleton.parents >= 0)[:, None], skeleton.joints[skeleton.parents], 0.0)
        return np.flatnonzero(np.abs(self.translations - offsets).max(axis=(0, 2)) > 1e-9)


def chosen_clip(skeleton: Skeleton, demo_animation: bool, motion: Clip | None) -> Clip | None:
    """The clip a writer adds: `motion` when given, else the demo clip when asked for, else none."""
    if motion is not None or not demo_animation:
        return motion
    return Clip("demo", *demo_clip(skeleton.joints, skeleton.parents))


def demo_clip(joints: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe times `(K,)` in seconds and each joint's local rotation at each, unit quaternions
    `(K,J,4)` as (x, y, z, w), in the rest frame's axes (which the writers' joint nodes keep).

    Every joint but the root swings sinusoidally about an axis perpendicular to the bone from its
    parent, an eighth of a period behind its parent, so chains bend in a travelling wave.
    """
    joints, parents = np.asarray(joints, np.float64), np.asarray(parents, np.int64)
    depth = np.zeros(len(joints))
    for joint in breadth_first(parents):
        if parents[joint] >= 0:
            depth[joint] = depth[parents[joint]] + 1
    bones = joints - joints[np.maximum(parents, 0)]
    times = np.linspace(0.0, DURATION, KEYFRAMES)
    angles = AMPLITUDE * np.sin(2 * np.pi * times[:, None] / DURATION - LAG * depth[None])
    angles[:, parents < 0] = 0.0
    rotations = Rotation.from_rotvec((angles[:, :, None] * bend_axes(bones)[None]).reshape(-1, 3))
    return times, rotations.as_quat().reshape(KEYFRAMES, len(joints), 4)


def bend_axes(bones: np.ndarray) -> np.ndarray:
    """`(J,3)` unit axes perpendicular to each bone and to the world axis least along it, so a bone
    swings towards that axis: upright ones sideways, sideways ones up and down, both seen from the
    front. Zero-length bones (the root's, coincident joints) are taken as upright."""
    length = np.linalg.norm(bones, axis=1, keepdims=True)
    directions = np.where(length > 1e-12, bones / np.maximum(length, 1e-12), (0.0, 1.0, 0.0))
    least = np.eye(3)[np.argmin(np.abs(directions), axis=1)]
    axes = np.cross(directions, least)
    return axes / np.linalg.norm(axes, axis=1, keepdims=True)
