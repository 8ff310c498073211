"""Mixamo's humanoid joint names, found from a skeleton's shape alone, so retargeting tools accept it.

The frame is glTF's: Y up, the character facing +Z, so its left is +X. A humanoid has a hips joint
with two legs reaching down, one either side, and a spine rising to the head, with an arm reaching
out to either side. Names and joint counts are not relied on, and extra branches (tails, fingers,
wings, hair) are tolerated, since generated skeletons have no names and vary in the rest.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rigcli.rig import Skeleton, breadth_first

PREFIX = "mixamorig:"
SPINE = ("Spine", "Spine1", "Spine2")  # hips to chest; the arms hang from the last one named
# A limb's names by offset from its upper joint (upper arm, thigh), whose bone and the next are the
# limb's two long ones: before it the arm's shoulder (clavicle); after it forearm and hand, or
# shin, foot and toes.
ARM = {-1: "Shoulder", 0: "Arm", 1: "ForeArm", 2: "Hand"}
LEG = {0: "UpLeg", 1: "Leg", 2: "Foot", 3: "ToeBase"}
SIDES = {"Left": 1.0, "Right": -1.0}  # the sign of x on that side of the character

MIN_EXTENT = 0.2  # of the skeleton's height: how far the legs reach down and the head rises above the hips
MIN_ARM_EXTENT = 0.1  # of the height: how far each arm reaches out sideways from the hips
MIRROR = 2.0  # the most one side's extent may exceed the other's
HEAD_TOP = 1.5  # how much longer than any neck bone a bone up to the top of the head is


def mixamo_names(skeleton: Skeleton) -> list[str] | None:
    """Joint names, Mixamo's (`mixamorig:LeftForeArm`) where a joint maps; None if not a humanoid.

    Joints that do not map keep their names, unless a mapped joint took it (then `joint<index>`).
    """
    roles = humanoid_roles(skeleton.joints, skeleton.parents)
    if roles is None:
        return None
    mapped = {PREFIX + role for role in roles.values()}
    return [
        PREFIX + roles[j] if j in roles else (f"joint{j}" if name in mapped else name)
        for j, name in enumerate(skeleton.names)
    ]


def humanoid_roles(joints: np.ndarray, parents: np.ndarray) -> dict[int, str] | None:
    """Joint index -> Mixamo role ("Hips", "LeftHand", ...) below the first joint, root first, that
    is a humanoid's hips; None when none is."""
    children = [np.flatnonzero(parents == j) for j in range(len(joints))]
    height = float(np.ptp(joints[:, 1]))
    for hips in breadth_first(parents).tolist() if height > 0 else []:
        roles = roles_below_hips(joints, parents, children, hips, height)
        if roles is not None:
            return roles
    return None


def roles_below_hips(
    joints: np.ndarray, parents: np.ndarray, children: list[np.ndarray], hips: int, height: float
) -> dict[int, str] | None:
    """The roles of a humanoid whose hips is `hips`, or None when that joint is not a humanoid's hips."""
    if len(children[hips]) < 3:  # a spine and two legs at least
        return None
    spine = spine_path(joints, parents, children, hips, height)
    if spine is None:
        return None
    centre = joints[hips]
    sideways = joints[:, 0] - centre[0]

    # Legs: the other branches of the hips; on either side the one reaching lowest.
    leg_branches = {int(c): subtree(children, int(c)) for c in children[hips] if c != spine[1]}
    legs = one_each_side(leg_branches, sideways, lambda tree, _: -joints[tree, 1].min())
    if legs is None or not balanced(
        [centre[1] - joints[leg_branches[c], 1].min() for c in legs.values()], MIN_EXTENT * height
    ):
        return None

    # Arms: branches off the spine between the hips and the head that reach out sideways; on either
    # side the lowest (ears and pigtails reach out too, from the head), then the most forward (wings
    # grow from the back).
    level = {int(c): i for i, joint in enumerate(spine[1:-1], 1) for c in children[joint] if c not in spine}
    arm_branches = {c: subtree(children, c) for c in level}

    def extent(tree: list[int], sign: float) -> float:
        return float((sign * sideways[tree]).max())

    def arm_key(tree: list[int], sign: float) -> tuple[bool, int, float]:
        return extent(tree, sign) >= MIN_ARM_EXTENT * height, -level[tree[0]], float(joints[tree, 2].mean())

    arms = one_each_side(arm_branches, sideways, arm_key)
    if arms is None or not balanced(
        [extent(arm_branches[c], SIDES[side]) for side, c in arms.items()], MIN_ARM_EXTENT * height
    ):
        return None

    chest = max(level[c] for c in arms.values())
    neck = neck_joints(joints, children, spine[chest + 1])
    roles = {hips: "Hips", **spine_roles(spine[1 : chest + 1]), **neck_roles(joints, neck)}
    for limbs, names in ((arms, ARM), (legs, LEG)):
        for side, first in limbs.items():
            limb = limb_roles(joints, chain(children, first), names)
            roles.update({j: side + role for j, role in limb.items()})
    return roles


def spine_path(
    joints: np.ndarray, parents: np.ndarray, children: list[np.ndarray], hips: int, height: float
) -> list[int] | None:
    """Joints from the hips up to the top of the head, or None when nothing below the hips rises
    high enough, and more than it leans away, to be a head.

    The top is the highest leaf, sideways distance counting against it (a hand raised in a T-pose is
    not the head).
    """
    centre = joints[hips]
    leaves = [j for j in subtree(children, hips)[1:] if len(children[j]) == 0]
    top = max(leaves, key=lambda j: joints[j, 1] - abs(joints[j, 0] - centre[0]))
    rise = joints[top, 1] - centre[1]
    if rise < MIN_EXTENT * height or rise < np.linalg.norm((joints[top] - centre)[[0, 2]]):
        return None
    path = [top]
    while path[-1] != hips:
        path.append(int(parents[path[-1]]))
    return path[::-1]


def one_each_side(
    branches: dict[int, list[int]], sideways: np.ndarray, key: Callable[[list[int], float], object]
) -> dict[str, int] | None:
    """Per side, of the branches whose joints lie on that side on average (`sideways`: each joint's
    x from the middle), the one of greatest `key(its joints, the side's sign)`; None if a side has none."""
    chosen = {}
    for side, sign in SIDES.items():
        sided = [c for c, tree in branches.items() if sign * sideways[tree].mean() > 0]
        if not sided:
            return None
        chosen[side] = max(sided, key=lambda c: key(branches[c], sign))
    return chosen


def balanced(extents: list[float], least: float) -> bool:
    """Both sides reach at least `least`, and neither more than `MIRROR` times the other."""
    return min(extents) >= least and max(extents) <= MIRROR * min(extents)


def neck_joints(joints: np.ndarray, children: list[np.ndarray], first: int) -> list[int]:
    """The chain up from the chest's child `first`, up to where it branches (ears, jaw, eyes) or
    turns down (hair hanging from the head)."""
    up = chain(children, first)
    heights = joints[up, 1]
    for i in range(1, len(up)):
        if heights[i:].min() < heights[i - 1]:
            return up[:i]
    return up


def spine_roles(spine: list[int]) -> dict[int, str]:
    """Spine, Spine1, Spine2 from the hips' child up to the chest, spread over as many joints as
    there are; the chest is always the last one named, and joints between keep their names."""
    picks = np.round(np.linspace(0, len(spine) - 1, min(len(spine), len(SPINE)))).astype(int)
    return {spine[p]: name for p, name in zip(picks, SPINE)}


def neck_roles(joints: np.ndarray, neck: list[int]) -> dict[int, str]:
    """Neck, Head and HeadTop_End over the joints from the chest up to the top of the head.

    The last joint is the head's top end when its bone is much longer than the neck's (it spans the
    skull). Of the rest, the first is the neck and the second the head, or the one the head; with
    more (a two-joint neck, a jaw) which is the head is a guess, and the second turns it either way.
    """
    bones = np.linalg.norm(np.diff(joints[neck], axis=0), axis=1)
    top = {neck.pop(): "HeadTop_End"} if len(neck) >= 3 and bones[-1] > HEAD_TOP * bones[:-1].max() else {}
    return {**top, neck[0]: "Neck", neck[1]: "Head"} if len(neck) >= 2 else {**top, neck[0]: "Head"}


def limb_roles(joints: np.ndarray, limb: list[int], names: dict[int, str]) -> dict[int, str]:
    """`names` by offset from the limb's upper joint: the start of the two consecutive bones that run
    farthest along the limb (upper arm and forearm, thigh and shin; not a clavicle, hip-side bone or
    foot)."""
    positions = joints[limb]
    direction = positions[-1] - positions[0]
    along = np.diff(positions, axis=0) @ (direction / max(float(np.linalg.norm(direction)), 1e-12))
    upper = int(np.argmax(along[:-1] + along[1:])) if len(along) >= 2 else 0
    return {limb[upper + offset]: name for offset, name in names.items() if 0 <= upper + offset < len(limb)}


def chain(children: list[np.ndarray], first: int) -> list[int]:
    """`first` and its descendants while each has one child, up to the first with none or several."""
    joints = [first]
    while len(children[joints[-1]]) == 1:
        joints.append(int(children[joints[-1]][0]))
    return joints


def subtree(children: list[np.ndarray], joint: int) -> list[int]:
    """`joint` and all its descendants, parents first."""
    joints, index = [joint], 0
    while index < len(joints):
        joints.extend(children[joints[index]].tolist())
        index += 1
    return joints
