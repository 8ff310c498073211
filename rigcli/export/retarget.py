"""A motion capture clip played on a humanoid rig: the clip's joints matched to the rig's Mixamo roles
by their names, each matched rig bone turned to point where the clip's bone points.

The rest poses differ (a T-pose capture, an A-pose character), so rotations are not copied: each
matched rig joint's world rotation is the clip joint's world rotation after the turn that carries
the rig's rest bones onto the clip's rest bones. Rig joints without a match follow their parent.
The hips carry the root motion, scaled by the ratio of the legs' lengths, the clip turned to start
facing the rig's front at the rig's place.
"""

from __future__ import annotations

import re
from collections.abc import Container, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from rigcli.errors import InputError, RigcliError
from rigcli.export.animation import Clip
from rigcli.geometry import unit
from rigcli.io.bvh import Motion, forward_kinematics
from rigcli.rig import Skeleton
from rigcli.skeleton.landmarks import level_axis
from rigcli.skeleton.names import PREFIX, SIDES, humanoid_roles, spine_roles

FPS = 30.0
# The words naming each limb joint, in the naming styles of CMU (Motionbuilder and 3dsMax), Mixamo,
# Unity, Unreal, Blender and 3ds Max Biped; "shoulder" is the clavicle unless a collar is named too.
LIMB_PARTS = {
    "UpLeg": ("upleg", "upperleg", "thigh", "hip", "femur"),
    "Leg": ("leg", "lowerleg", "knee", "shin", "calf"),
    "Foot": ("foot", "ankle"),
    "ToeBase": ("toebase", "toe", "toes", "ball"),
    "Shoulder": ("shoulder", "collar", "clavicle"),
    "Arm": ("arm", "upperarm"),
    "ForeArm": ("forearm", "lowerarm", "elbow"),
    "Hand": ("hand", "wrist", "palm"),
}
CENTRE_PARTS = {"Hips": ("hips", "pelvis", "hip"), "Head": ("head",)}
SIDE_WORDS = {"left": "Left", "l": "Left", "right": "Right", "r": "Right"}
COLLARS = ("collar", "clavicle")
NEEDED = ("Hips", "Head", *(side + part for side in SIDES for part in ("UpLeg", "Leg", "Foot", "Arm", "ForeArm")))
PARALLEL = 0.05  # the flatness of bones within about 4° of one line: they fix no turn about it
FRONT = np.array([0.0, 0.0, 1.0])  # the way a humanoid rig faces, as names.py reads it
FEET = tuple(side + part for side in SIDES for part in ("Foot", "ToeBase"))


def motion_roles(motion: Motion) -> dict[str, int]:
    """Mixamo role ("Hips", "LeftForeArm", ...) -> clip joint (see `named_roles`)."""
    return named_roles(motion.names, motion.parents)


def named_roles(names: Sequence[str], parents: np.ndarray) -> dict[str, int]:
    """Mixamo role -> joint of a skeleton whose joints are `names`, parents first: the limbs, hips
    and head by their names, the spine and neck as the joints between (`InputError` when the
    names are no humanoid's)."""
    parents = np.asarray(parents)
    words = [name_words(name) for name in names]
    collared = {side for side, part in map(side_and_part, words) if side and part in COLLARS}
    roles: dict[str, int] = {}
    for joint, name in enumerate(words):  # parents first: the wrist keeps the hand's role, not a joint below
        role = name_role(name, collared)
        if role is not None and role not in roles:
            roles[role] = joint
    if "Hips" not in roles:
        roles["Hips"] = int(np.flatnonzero(parents < 0)[0])
    missing = [role for role in NEEDED if role not in roles]
    if missing:
        raise InputError(f"the motion is not a humanoid's: no joint is named as its {', '.join(missing)}")
    roles.update(trunk_roles(parents, roles))
    return roles


def name_role(words: list[str], collared: Container[str] = ()) -> str | None:
    """The role a joint name's words give ("LeftUpLeg" for `thigh.L`), or None; `collared`: the
    sides whose clavicle is named a collar, where the shoulder is the upper arm (3dsMax style)."""
    side, part = side_and_part(words)
    if part == "shoulder" and side in collared:
        part = "arm"
    table = LIMB_PARTS if side else CENTRE_PARTS
    return next((side + role for role, parts in table.items() if part in parts), None)


def name_words(name: str) -> list[str]:
    """A joint name's words in lower case, without prefixes (`mixamorig:`, `Bip01`) or numbers."""
    name = name.rsplit(":", 1)[-1]
    words = [w.lower() for w in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+", name)]
    return [w for w in words if w != "bip"]


def side_and_part(words: list[str]) -> tuple[str, str]:
    """("Left", "Right" or "", the rest of the name run together): `LeftUpLeg`, `L_Thigh`,
    `thigh.L` and `lhand` all say which side."""
    sides = [SIDE_WORDS[w] for w in words if w in SIDE_WORDS]
    part = "".join(w for w in words if w not in SIDE_WORDS)
    if sides:
        return sides[0], part
    known = {p for parts in LIMB_PARTS.values() for p in parts}
    for word, side in SIDE_WORDS.items():
        if part.startswith(word) and part[len(word):] in known and part not in known:
            return side, part[len(word):]
    return "", part


def trunk_roles(parents: np.ndarray, roles: dict[str, int]) -> dict[str, int]:
    """Spine, Spine1, Spine2 and Neck among the joints from the hips up to the head: the chest is
    the one both arms hang from, the spine roles are spread below it as the rig's are, the neck is
    the joint above it."""
    path = [roles["Head"]]
    while path[-1] != roles["Hips"]:
        if parents[path[-1]] < 0:
            raise InputError("the motion is not a humanoid's: its head does not hang from its hips")
        path.append(int(parents[path[-1]]))
    path.reverse()
    arms = [ancestors(parents, roles[side + "Arm"]) for side in SIDES]
    chest = max(i for i, joint in enumerate(path) if all(joint in arm for arm in arms))
    trunk = {role: joint for joint, role in spine_roles(path[1 : chest + 1]).items()} if chest > 0 else {}
    if chest + 1 < len(path) - 1:
        trunk["Neck"] = path[chest + 1]
    return trunk


def ancestors(parents: np.ndarray, joint: int) -> set[int]:
    """`joint` and every joint above it."""
    found = {joint}
    while parents[joint] >= 0:
        joint = int(parents[joint])
        found.add(joint)
    return found


def retarget(motion: Motion, skeleton: Skeleton, fps: float = FPS) -> Clip:
    """`motion` played on `skeleton` (Y up, facing +Z or along X), resampled to `fps`, named as the
    motion, walking the way the rig faces; `RigcliError` when the skeleton is not a humanoid's,
    `InputError` when the motion is not."""
    rig_roles = skeleton_roles(skeleton)
    if rig_roles is None:
        raise RigcliError("--motion needs a humanoid, and the skeleton is not one (Y up, facing +Z)")
    turn = facing_turn(rig_front(skeleton, rig_roles), FRONT)
    if not np.allclose(turn, np.eye(3)):  # played on the rig turned to face +Z, then turned back
        clip = retarget(motion, Skeleton(skeleton.joints @ turn.T, skeleton.parents, skeleton.names), fps)
        rotations = Rotation.from_matrix(turn.T @ Rotation.from_quat(clip.rotations.reshape(-1, 4)).as_matrix() @ turn)
        return Clip(clip.name, clip.times, continuous(rotations.as_quat().reshape(clip.rotations.shape)),
                    clip.translations @ turn, clip.fps)
    sources = motion_roles(motion)
    targets = {role: joint for joint, role in rig_roles.items() if role in sources}

    duration = (len(motion.frames) - 1) * motion.frame_time
    times = np.minimum(np.arange(int(duration * fps + 1e-6) + 1) / fps, duration)
    world, positions = forward_kinematics(motion.parents, *resampled(motion, times))
    turn = frame_change(motion.rest_positions(), sources)
    world = turn @ world @ turn.T
    positions = positions @ turn.T
    rest = motion.rest_positions() @ turn.T
    heading = facing_turn(world[0, sources["Hips"]] @ FRONT, FRONT)

    # Each joint's world rotation from its rest, in the rig's frame: matched joints as the clip's,
    # after the rest-pose correction; the others as their parents'.
    corrections = rest_corrections(skeleton, targets, rest, sources)
    poses = np.tile(np.eye(3), (len(times), len(skeleton), 1, 1))
    for joint in skeleton.topological_order():
        role = rig_roles.get(int(joint))
        if role in targets:
            poses[:, joint] = heading @ world[:, sources[role]] @ corrections[joint]
        elif skeleton.parents[joint] >= 0:
            poses[:, joint] = poses[:, skeleton.parents[joint]]
    local = poses.copy()
    moving = skeleton.parents >= 0
    local[:, moving] = np.swapaxes(poses[:, skeleton.parents[moving]], -1, -2) @ poses[:, moving]
    quaternions = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_quat().reshape(len(times), len(skeleton), 4)

    parent_positions = np.where(moving[:, None], skeleton.joints[skeleton.parents], 0.0)
    translations = np.tile(skeleton.joints - parent_positions, (len(times), 1, 1))
    translations[:, targets["Hips"]] += hips_travel(positions, rest, sources, skeleton.joints, targets, heading)
    return Clip(motion.name, times, continuous(quaternions), translations, fps)


def rig_front(skeleton: Skeleton, roles: dict[int, str]) -> np.ndarray:
    """The way a humanoid rig faces, +Z, -Z, +X or -X: across its left (from its right up leg to its
    left one), snapped to an axis as the template's sides are (`landmarks.level_axis`)."""
    at = {role: skeleton.joints[joint] for joint, role in roles.items()}
    if "LeftUpLeg" not in at or "RightUpLeg" not in at:
        return FRONT
    return np.cross(level_axis(at["LeftUpLeg"] - at["RightUpLeg"]), [0.0, 1.0, 0.0])


def skeleton_roles(skeleton: Skeleton) -> dict[int, str] | None:
    """Joint -> Mixamo role of a humanoid rig: as its names say where it has Mixamo's (the template,
    a Mixamo rig), else as its shape says (names.py); None when it is no humanoid."""
    if PREFIX + "Hips" in skeleton.names:
        return {j: name[len(PREFIX):] for j, name in enumerate(skeleton.names) if name.startswith(PREFIX)}
    return humanoid_roles(skeleton.joints, skeleton.parents)


def resampled(motion: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The clip's local rotations `(K,J,4)` and translations `(K,J,3)` at `times`: rotations
    interpolated along the sphere, translations linearly."""
    rotations, translations = motion.local_pose()
    frames = np.arange(len(motion.frames)) * motion.frame_time
    if len(frames) == 1:
        return np.repeat(rotations, len(times), axis=0), np.repeat(translations, len(times), axis=0)
    keys = np.stack([Slerp(frames, Rotation.from_quat(rotations[:, j]))(times).as_quat()
                     for j in range(len(motion.names))], axis=1)
    flat = translations.reshape(len(frames), -1)
    moved = np.stack([np.interp(times, frames, column) for column in flat.T], axis=1)
    return keys, moved.reshape(len(times), *translations.shape[1:])


def body_frame(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """`(3,3)` columns: the body's left, up and front (left x up) directions, left made level."""
    left = left - (left @ up) * up
    left = left / np.linalg.norm(left)
    return np.stack([left, up, np.cross(left, up)], axis=1)


def frame_change(rest: np.ndarray, sources: dict[str, int]) -> np.ndarray:
    """The rotation from the clip's axes to the rig's, where a humanoid stands Y up facing +Z with
    its left at +X: the clip's up is the axis nearest its hips-to-head direction in the rest pose
    (BVH files are Y or Z up), its left the way from its right thigh to its left."""
    rise = rest[sources["Head"]] - rest[sources["Hips"]]
    up = np.zeros(3)
    up[np.argmax(np.abs(rise))] = np.sign(rise[np.argmax(np.abs(rise))])
    return body_frame(rest[sources["LeftUpLeg"]] - rest[sources["RightUpLeg"]], up).T


def facing_turn(facing: np.ndarray, front: np.ndarray) -> np.ndarray:
    """The turn about +Y that carries the level part of `facing` onto the level part of `front`."""
    angle = np.arctan2(facing[0], facing[2]) - np.arctan2(front[0], front[2])
    return Rotation.from_rotvec([0.0, -angle, 0.0]).as_matrix()


def rest_corrections(
    skeleton: Skeleton, targets: dict[str, int], rest: np.ndarray, sources: dict[str, int]
) -> dict[int, np.ndarray]:
    """Per matched rig joint, the rotation carrying its rest bones (to the nearest matched joint down
    each branch) onto the clip's rest bones between the same roles; a joint with no such bone (a
    hand, the head) takes its matched parent's."""
    roles = {joint: role for role, joint in targets.items()}
    children = [np.flatnonzero(skeleton.parents == j) for j in range(len(skeleton))]
    corrections: dict[int, np.ndarray] = {}
    for joint in skeleton.topological_order().tolist():
        if joint not in roles:
            continue
        ends = [below for child in children[joint] for below in nearest_matched(children, int(child), roles)]
        rig_bones = skeleton.joints[ends] - skeleton.joints[joint]
        clip_bones = rest[[sources[roles[e]] for e in ends]] - rest[sources[roles[joint]]]
        usable = (np.linalg.norm(rig_bones, axis=1) > 1e-9) & (np.linalg.norm(clip_bones, axis=1) > 1e-9)
        if usable.any():
            clip_bones, rig_bones = unit(clip_bones[usable]), unit(rig_bones[usable])
            if min(flatness(clip_bones), flatness(rig_bones)) < PARALLEL:  # no turn about the bones to fit
                clip_bones, rig_bones = clip_bones[:1], rig_bones[:1]
            corrections[joint] = Rotation.align_vectors(clip_bones, rig_bones)[0].as_matrix()
        else:
            above = int(skeleton.parents[joint])
            while above >= 0 and above not in corrections:
                above = int(skeleton.parents[above])
            corrections[joint] = corrections[above] if above >= 0 else np.eye(3)
    return corrections


def flatness(directions: np.ndarray) -> float:
    """How far unit `directions` `(N,3)` are from all lying along one line: 0 when they do (or N is 1)."""
    return float(np.linalg.svd(directions, compute_uv=False)[1]) if len(directions) > 1 else 0.0


def nearest_matched(children: list[np.ndarray], first: int, roles: dict[int, str]) -> list[int]:
    """The matched joints nearest the top of the branch from `first`: none below another."""
    if first in roles:
        return [first]
    return [joint for child in children[first] for joint in nearest_matched(children, int(child), roles)]


def hips_travel(
    positions: np.ndarray, rest: np.ndarray, sources: dict[str, int], joints: np.ndarray,
    targets: dict[str, int], heading: np.ndarray,
) -> np.ndarray:
    """`(K,3)` the rig's hips' way from their rest place: the clip's, scaled by the ratio of the legs'
    lengths (hips above the feet); level from where the clip starts, turned with it, and height
    above the clip's lowest foot over the whole clip."""
    feet = [role for role in FEET if role in targets]
    if not feet:
        raise RigcliError("--motion needs a humanoid with feet, and the skeleton's legs end at the knees")
    hips = sources["Hips"]
    clip_ground, rig_ground = rest[[sources[f] for f in feet], 1].min(), joints[[targets[f] for f in feet], 1].min()
    scale = (joints[targets["Hips"], 1] - rig_ground) / max(rest[hips, 1] - clip_ground, 1e-9)
    travel = (positions[:, hips] - positions[0, hips]) @ heading.T * scale
    lowest = positions[:, [sources[f] for f in feet], 1].min()
    travel[:, 1] = rig_ground + scale * (positions[:, hips, 1] - lowest) - joints[targets["Hips"], 1]
    return travel


def continuous(quaternions: np.ndarray) -> np.ndarray:
    """`(K,J,4)` quaternions with signs flipped so that each key is on the near side of the last,
    for players that interpolate the components."""
    quaternions = quaternions.copy()
    for k in range(1, len(quaternions)):
        flip = (quaternions[k] * quaternions[k - 1]).sum(axis=1) < 0
        quaternions[k, flip] *= -1
    return quaternions
