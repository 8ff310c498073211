"""Mixamo names land on the joints they name, on real humanoids, and on nothing else."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import RIGGED, requires_shared
from rigcli.data.synth import animals, humanoid
from rigcli.io.rignet import read_rignet
from rigcli.rig import Skeleton
from rigcli.skeleton.names import PREFIX, humanoid_roles, mixamo_names

MANNEQUIN_RIG = Path(__file__).resolve().parents[1] / "examples" / "mannequin_rig.txt"
HUMANOIDS = ["khronos_CesiumMan", "khronos_RiggedFigure", "godot_platformer_player",
             "quaternius_Female_Casual", "quaternius_Male_Casual"]
NOT_HUMANOIDS = ["quaternius_Snake", "quaternius_Wolf", "khronos_Fox", "quaternius_Spider", "quaternius_Trex",
                 "quaternius_Fish1", "godot_LeftHandHumanoid", "khronos_RiggedSimple"]
CORE = ["Hips", "Spine", "Head", "LeftArm", "LeftForeArm", "RightArm", "RightForeArm",
        "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot"]

# Source joint names of each Mixamo role, read off the rigs by hand.
EXPECTED = {
    "mannequin": {
        "Hips": "hips", "Spine": "spine1", "Spine1": "spine2", "Spine2": "spine3", "Neck": "neck1", "Head": "head",
        "LeftArm": "left_shoulder", "LeftForeArm": "left_elbow", "LeftHand": "left_wrist",
        "RightArm": "right_shoulder", "RightForeArm": "right_elbow", "RightHand": "right_wrist",
        "LeftUpLeg": "left_hip", "LeftLeg": "left_knee", "LeftFoot": "left_ankle", "LeftToeBase": "left_toe",
        "RightUpLeg": "right_hip", "RightLeg": "right_knee", "RightFoot": "right_ankle", "RightToeBase": "right_toe",
    },
    "khronos_CesiumMan": {
        "Hips": "Skeleton_torso_joint_1", "Spine": "Skeleton_torso_joint_2", "Spine1": "torso_joint_3",
        "Neck": "Skeleton_neck_joint_1", "Head": "Skeleton_neck_joint_2",
        "LeftArm": "Skeleton_arm_joint_L__4_", "LeftForeArm": "Skeleton_arm_joint_L__3_",
        "LeftHand": "Skeleton_arm_joint_L__2_", "RightHand": "Skeleton_arm_joint_R__3_",
        "LeftUpLeg": "leg_joint_L_1", "LeftLeg": "leg_joint_L_2", "LeftFoot": "leg_joint_L_3",
        "LeftToeBase": "leg_joint_L_5", "RightFoot": "leg_joint_R_3",
    },
    # The legs hang from "Body", which also holds the spine; its "Hips" is the spine's first joint.
    "quaternius_Female_Casual": {
        "Hips": "Body", "Spine": "Hips", "Spine1": "Abdomen", "Spine2": "Torso", "Neck": "Neck", "Head": "Head",
        "LeftShoulder": "Shoulder.L", "LeftArm": "UpperArm.L", "LeftForeArm": "LowerArm.L", "LeftHand": "Palm.L",
        "RightShoulder": "Shoulder.R", "RightHand": "Palm.R",
        "LeftUpLeg": "UpperLeg.L", "LeftLeg": "LowerLeg.L", "LeftFoot": "Foot.L", "RightFoot": "Foot.R",
    },
    # Its feet point to +Z, so its left is +X, where the source put the joints it calls r-*.
    "godot_platformer_player": {
        "Hips": "hip", "Spine": "waist", "Spine1": "chest", "Neck": "neck",
        "LeftArm": "r-arm", "LeftForeArm": "r-forearm", "RightArm": "l-arm",
        "LeftUpLeg": "r-thigh", "LeftLeg": "r-leg", "LeftFoot": "r-foot", "RightFoot": "l-foot",
    },
}


def skeleton_of(name: str) -> Skeleton:
    return read_rignet(MANNEQUIN_RIG if name == "mannequin" else RIGGED / f"{name}_rig.txt")[0]


def named_roles(skeleton: Skeleton) -> dict[str, str]:
    """Mixamo role -> the joint's source name."""
    roles = humanoid_roles(skeleton.joints, skeleton.parents)
    assert roles is not None, "not detected as a humanoid"
    return {role: skeleton.names[j] for j, role in roles.items()}


def ancestors(skeleton: Skeleton, joint: int) -> list[int]:
    chain = []
    while skeleton.parents[joint] >= 0:
        joint = int(skeleton.parents[joint])
        chain.append(joint)
    return chain


def assert_humanoid_layout(skeleton: Skeleton) -> None:
    """The roles sit where a body has them: sides by x, limbs in order down their chains, the head on top."""
    roles = humanoid_roles(skeleton.joints, skeleton.parents)
    assert roles is not None
    joint = {role: j for j, role in roles.items()}
    assert set(CORE) <= set(joint), set(CORE) - set(joint)
    x, y = skeleton.joints[:, 0] - skeleton.joints[joint["Hips"], 0], skeleton.joints[:, 1]
    for role, j in joint.items():
        if role.startswith(("Left", "Right")):
            assert (x[j] > 0) == role.startswith("Left"), role
            assert joint["Hips"] in ancestors(skeleton, j)
    for side in ("Left", "Right"):
        arm = [joint[side + part] for part in ("Shoulder", "Arm", "ForeArm", "Hand") if side + part in joint]
        leg = [joint[side + part] for part in ("UpLeg", "Leg", "Foot", "ToeBase") if side + part in joint]
        for limb in (arm, leg):
            assert all(upper in ancestors(skeleton, lower) for upper, lower in zip(limb, limb[1:]))
        assert np.all(np.abs(x[arm[1:]]) >= np.abs(x[arm[0]]) - 1e-9)  # reaching out from the body
        assert np.all(np.diff(y[leg[:3]]) < 0)  # hip, knee, ankle downwards
        assert joint["Spine"] in ancestors(skeleton, arm[0]) and joint["Spine"] not in ancestors(skeleton, leg[0])
    spine = [joint[r] for r in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head") if r in joint]
    assert all(lower in ancestors(skeleton, upper) for lower, upper in zip(spine, spine[1:]))
    # The head is the top of the body's middle: nothing central rises above it but what it carries.
    central = np.abs(x) < 0.05 * np.ptp(y)
    above = np.flatnonzero(central & (y > y[joint["Head"]] + 1e-9))
    assert all(joint["Head"] in ancestors(skeleton, j) for j in above)


def test_mannequin_gets_every_name():
    assert named_roles(skeleton_of("mannequin")) == EXPECTED["mannequin"]
    assert_humanoid_layout(skeleton_of("mannequin"))


@requires_shared
@pytest.mark.parametrize("name", [n for n in EXPECTED if n != "mannequin"])
def test_real_humanoids_map_onto_the_right_joints(name):
    got = named_roles(skeleton_of(name))
    assert {role: got.get(role) for role in EXPECTED[name]} == EXPECTED[name]


@requires_shared
@pytest.mark.parametrize("name", HUMANOIDS)
def test_real_humanoids_are_laid_out_like_bodies(name):
    assert_humanoid_layout(skeleton_of(name))


@requires_shared
@pytest.mark.parametrize("name", NOT_HUMANOIDS)
def test_animals_hands_and_objects_are_not_humanoids(name):
    assert mixamo_names(skeleton_of(name)) is None


def test_procedural_humanoids_are_and_procedural_animals_are_not():
    for seed in range(12):  # seed 9 has wings and pigtails, which reach out like arms
        skeleton = humanoid.sample_humanoid(np.random.default_rng(seed)).skeleton
        assert_humanoid_layout(skeleton)
        roles = named_roles(skeleton)
        # The generator names its joints for what they are.
        for side in ("left", "right"):
            limbs = {"Arm": "shoulder", "ForeArm": "elbow", "Hand": "wrist", "UpLeg": "hip", "Leg": "knee"}
            for role, name in limbs.items():
                assert roles[side.capitalize() + role] == f"{side}_{name}", (seed, role)
        head = skeleton.names.index("head")
        assert roles["Head"] in [skeleton.names[j] for j in [head, *ancestors(skeleton, head)]], seed
        for sample in (animals.sample_quadruped, animals.sample_serpent, animals.sample_arthropod):
            skeleton = sample(np.random.default_rng(seed)).skeleton
            assert humanoid_roles(skeleton.joints, skeleton.parents) is None, (sample.__name__, seed)


def without_leaves(skeleton: Skeleton, leaves: np.ndarray) -> Skeleton:
    keep = np.setdiff1d(np.arange(len(skeleton)), leaves)
    index = {int(old): new for new, old in enumerate(keep)}
    parents = [index[int(skeleton.parents[j])] if skeleton.parents[j] >= 0 else -1 for j in keep]
    return Skeleton(skeleton.joints[keep], np.array(parents), [skeleton.names[j] for j in keep])


def test_messy_skeletons_still_map():
    """As a generated skeleton may come: jittered, toes missing, a spine joint more, mirrored."""
    skeleton = skeleton_of("mannequin")
    noise = np.random.default_rng(0).normal(0, 0.01 * np.ptp(skeleton.joints[:, 1]), skeleton.joints.shape)
    assert named_roles(Skeleton(skeleton.joints + noise, skeleton.parents, skeleton.names)) == EXPECTED["mannequin"]

    no_toes = without_leaves(skeleton, np.flatnonzero(["toe" in n for n in skeleton.names]))
    assert named_roles(no_toes) == {r: n for r, n in EXPECTED["mannequin"].items() if "Toe" not in r}

    # A fourth spine joint between spine3 and what hangs from it: still Spine, Spine1, Spine2 bottom to chest.
    spine3, neck = skeleton.names.index("spine3"), skeleton.names.index("neck1")
    joints = np.vstack([skeleton.joints, (skeleton.joints[spine3] + skeleton.joints[neck]) / 2])
    parents = np.append(np.where(skeleton.parents == spine3, len(skeleton), skeleton.parents), spine3)
    longer = Skeleton(joints, parents, (*skeleton.names, "spine4"))
    roles = named_roles(longer)
    spine = (roles["Spine"], roles["Spine1"], roles["Spine2"], roles["Neck"])
    assert spine == ("spine1", "spine3", "spine4", "neck1")

    mirrored = Skeleton(skeleton.joints * (-1, 1, 1), skeleton.parents, skeleton.names)
    roles = named_roles(mirrored)
    assert roles["LeftHand"] == "right_wrist" and roles["RightFoot"] == "left_ankle"


def test_names_are_prefixed_unique_and_keep_the_unmapped():
    skeleton = skeleton_of("mannequin")
    # An unmapped joint already called what a mapped joint becomes gives way.
    names = list(skeleton.names)
    names[names.index("left_hand")] = PREFIX + "Hips"
    names = mixamo_names(Skeleton(skeleton.joints, skeleton.parents, names))
    assert len(set(names)) == len(names)
    assert names[skeleton.names.index("hips")] == "mixamorig:Hips"
    assert names[skeleton.names.index("left_elbow")] == "mixamorig:LeftForeArm"
    assert names[skeleton.names.index("left_hand")] == f"joint{skeleton.names.index('left_hand')}"
    assert names[skeleton.names.index("right_hand")] == "right_hand"
