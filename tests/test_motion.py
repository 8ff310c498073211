"""`rig --motion CLIP.bvh`: BVH clips read, retargeted by joint names onto humanoid rigs, and
written as an animation that consumers play."""

from __future__ import annotations

import functools
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation

from conftest import RIGGED, SHARED, assert_rigcheck_passes, requires_rigcheck, requires_shared
from test_fbx import RIGCHECK_HOME, Y_UP_TO_BLENDER, blender_pose
from rigcli.errors import InputError, RigcliError
from rigcli.export.animation import Clip
from rigcli.export.formats import write_rig
from rigcli.export.retarget import motion_roles, name_role, name_words, resampled, retarget, skeleton_roles
from rigcli.io.bvh import Motion, forward_kinematics, parse_bvh, read_bvh
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.rig import Rig, Skeleton, top_k_weights
from rigcli.skeleton.names import humanoid_roles
from rigcli.skinning.lbs import linear_blend_skinning, pose_transforms

MOTION = SHARED / "data" / "motion"
WALK = MOTION / "cmu_131_01_walk.bvh"
CLIPS = {"cmu_01_01_jump": 600, "cmu_131_01_walk": 800, "cmu_131_03_hop": 600}  # frames, from the README
# The humanoids of data/rigged whose artist skeletons read as humanoids (names.mixamo_names).
HUMANOIDS = ["khronos_CesiumMan", "khronos_RiggedFigure", "quaternius_Male_Casual", "quaternius_Female_Casual",
             "godot_platformer_player"]
# Seconds into the walk clip where the walking starts (README: a walk forward from about frame 500).
# Before it the capture dances: its left foot rises above its knee, and a T-posed character's arms
# (Quaternius) swing a hand a little further than the model's height.
WALKING = 4.0

TWO_JOINTS = """HIERARCHY
ROOT hips
{
  OFFSET 0 1 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT knee
  {
    OFFSET 0 -1 0
    CHANNELS 6 Xrotation Yrotation Zrotation Xposition Yposition Zposition
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
0 0 0 0 0 0   0 0 0 0 0 0
1 2 3 90 0 0  90 0 0 0 0.5 0
"""


def test_reader_composes_each_joints_channels_in_the_order_the_file_lists_them() -> None:
    motion = parse_bvh(TWO_JOINTS)
    assert motion.names == ("hips", "knee") and motion.parents.tolist() == [-1, 0]
    assert motion.channels[1][:3] == ("Xrotation", "Yrotation", "Zrotation") and motion.frame_time == 0.5
    world, positions = forward_kinematics(motion.parents, *motion.local_pose())
    np.testing.assert_allclose(positions[0], [[0, 1, 0], [0, 0, 0]], atol=1e-12)
    # Frame 1: the hips moved by (1, 2, 3) and turned 90° about Z; the knee's offset, lengthened
    # by its own position channel to (0, -0.5, 0), is turned with them to +X.
    np.testing.assert_allclose(positions[1], [[1, 3, 3], [1.5, 3, 3]], atol=1e-12)
    expected = Rotation.from_euler("z", 90, degrees=True) * Rotation.from_euler("x", 90, degrees=True)
    np.testing.assert_allclose(world[1, 1], expected.as_matrix(), atol=1e-12)


@pytest.mark.parametrize("broken, words", [
    (TWO_JOINTS.replace("MOTION", "MOTON"), "no MOTION"),
    (TWO_JOINTS.replace("Frames: 2", "Frames: 3"), "not 3 frames of 12 channels"),
    (TWO_JOINTS.replace("Xrotation Yrotation Zrotation", "Xrotation Yrotation Wrotation"), "unknown channels"),
    (TWO_JOINTS.replace("OFFSET 0 -1 0\n    CHANNELS", "OFFSET 0 -1\n    CHANNELS"), "OFFSET of knee"),
    (TWO_JOINTS.replace("  }\n}\nMOTION", "  }\nMOTION"), "braces"),
    (TWO_JOINTS.replace("1 2 3 90", "1 2 x 90"), "non-number"),
    (TWO_JOINTS.replace("HIERARCHY", ""), "HIERARCHY"),
    ("", "MOTION"),
])
def test_a_malformed_bvh_is_one_input_error_naming_the_file(tmp_path: Path, broken: str, words: str) -> None:
    path = tmp_path / "broken.bvh"
    path.write_text(broken)
    with pytest.raises(InputError) as error:
        read_bvh(path)
    message = str(error.value)
    assert "\n" not in message and str(path) in message and words in message


@pytest.mark.parametrize("name, role", [
    ("LeftUpLeg", "LeftUpLeg"), ("mixamorig:RightForeArm", "RightForeArm"), ("L_Thigh", "LeftUpLeg"),
    ("thigh.R", "RightUpLeg"), ("upperarm_l", "LeftArm"), ("LeftUpperLeg", "LeftUpLeg"), ("calf_r", "RightLeg"),
    ("Bip01 L Forearm", "LeftForeArm"), ("LeftKnee", "LeftLeg"), ("rhand", "RightHand"), ("LeftToe", "LeftToeBase"),
    ("mixamorig:Hips", "Hips"), ("pelvis", "Hips"), ("Bip01 Head", "Head"), ("clavicle_l", "LeftShoulder"),
    ("LHipJoint", None), ("LeftHandIndex1", None), ("LThumb", None), ("lowerback", None), ("HeadTop_End", None),
    ("mixamorig:LeftToe_End", None),
])
def test_joint_names_of_every_style_give_their_role(name: str, role: str | None) -> None:
    assert name_role(name_words(name)) == role


def test_the_shoulder_is_the_upper_arm_where_a_collar_is_named() -> None:
    assert name_role(name_words("LeftShoulder")) == "LeftShoulder"
    assert name_role(name_words("LeftShoulder"), {"Left"}) == "LeftArm"
    assert name_role(name_words("LeftCollar"), {"Left"}) == "LeftShoulder"


@requires_shared
@pytest.mark.parametrize("clip, frames", CLIPS.items())
def test_reader_reads_the_cmu_clips(clip: str, frames: int) -> None:
    motion = read_bvh(MOTION / f"{clip}.bvh")
    assert motion.frames.shape == (frames, 96) and len(motion.names) == 31
    assert motion.frame_time == pytest.approx(1 / 120, rel=1e-3)
    assert motion.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    rest = motion.rest_positions()
    roles = motion_roles(motion)
    assert rest[roles["Hips"], 1] - rest[roles["LeftFoot"], 1] == pytest.approx(15, abs=2)  # "about 17 units high"


@requires_shared
def test_both_cmu_naming_styles_give_the_same_roles() -> None:
    motionbuilder = motion_roles(read_bvh(MOTION / "cmu_01_01_jump.bvh"))
    max_style = read_bvh(WALK)
    roles = motion_roles(max_style)
    assert set(roles) == set(motionbuilder) and len(roles) == 22
    assert {role: max_style.names[j] for role, j in roles.items() if "Left" in role} == {
        "LeftUpLeg": "LeftHip", "LeftLeg": "LeftKnee", "LeftFoot": "LeftAnkle", "LeftToeBase": "LeftToe",
        "LeftShoulder": "LeftCollar", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftElbow", "LeftHand": "LeftWrist",
    }
    trunk = [max_style.names[roles[role]] for role in ("Spine", "Spine1", "Spine2", "Neck")]
    assert trunk == ["lowerback", "Chest", "Chest2", "lowerneck"]


@functools.cache
def artist_rig(name: str) -> Rig:
    """The model with its artist's skeleton and weights."""
    mesh = load_mesh(RIGGED / f"{name}.obj")
    skeleton, weights = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    return Rig(mesh, skeleton, weights)


def posed(skeleton: Skeleton, clip: Clip, key: int) -> np.ndarray:
    """`(J,4,4)` skinning transforms at the clip's key: its rotations by the rig's LBS, then its
    translations, which move only joints whose ancestors do not turn (the hips below a still root)."""
    transforms = pose_transforms(skeleton, Rotation.from_quat(clip.rotations[key]).as_matrix())
    offsets = skeleton.joints - np.where((skeleton.parents >= 0)[:, None], skeleton.joints[skeleton.parents], 0.0)
    moved = clip.translations[key] - offsets
    for joint in skeleton.topological_order():
        if skeleton.parents[joint] >= 0:
            moved[joint] += moved[skeleton.parents[joint]]
    transforms[:, :3, 3] += moved
    return transforms


@requires_shared
@pytest.mark.parametrize("name", HUMANOIDS)
def test_the_walk_on_each_humanoid_keeps_legs_under_hips_moves_no_vertex_far_and_goes_forward(name: str) -> None:
    assert_walks_sanely(artist_rig(name))


@requires_shared
def test_a_humanoid_modelled_facing_x_walks_the_way_it_faces_as_it_would_facing_z() -> None:
    artist = artist_rig("khronos_CesiumMan").skeleton  # faces +Z; named as Mixamo's, as the template is
    roles = skeleton_roles(artist)
    names = tuple(f"mixamorig:{roles[j]}" if j in roles else name for j, name in enumerate(artist.names))
    skeleton = Skeleton(artist.joints, artist.parents, names)
    turn = Rotation.from_rotvec([0.0, np.pi / 2, 0.0]).as_matrix()  # a quarter turn about Y: +Z to +X
    sideways = Skeleton(skeleton.joints @ turn.T, skeleton.parents, skeleton.names)
    clip, turned = retarget(read_bvh(WALK), skeleton), retarget(read_bvh(WALK), sideways)
    hips = [j for j, role in skeleton_roles(skeleton).items() if role == "Hips"][0]
    walked = turned.translations[-1, hips] - turned.translations[0, hips]
    assert walked[0] > 2 * abs(walked[2])  # along +X, where it faces
    assert np.allclose(turned.translations, clip.translations @ turn.T, atol=1e-9)
    expected = turn @ Rotation.from_quat(clip.rotations.reshape(-1, 4)).as_matrix() @ turn.T
    assert np.allclose(Rotation.from_quat(turned.rotations.reshape(-1, 4)).as_matrix(), expected, atol=1e-9)


def assert_walks_sanely(rig: Rig, knee_rise: float = 0.01) -> None:
    """The walk played on `rig`, once it is walking: its feet below its knees, its knees below its
    hips (or above them by at most `knee_rise` of the height), no vertex further from its rest
    place than the model's height, and the hips going forward."""
    skeleton = rig.skeleton
    roles = {role: joint for joint, role in skeleton_roles(skeleton).items()}
    clip = retarget(read_bvh(WALK), skeleton)
    assert clip.fps == 30 and len(clip.times) == 200  # 800 frames at 120 fps
    height = float(np.ptp(rig.mesh.vertices[:, 1]))
    hips = []
    for key in np.flatnonzero(clip.times >= WALKING):
        transforms = posed(skeleton, clip, key)
        joints = transforms[:, :3, 3] + np.einsum("jab,jb->ja", transforms[:, :3, :3], skeleton.joints)
        hips.append(joints[roles["Hips"]])
        # The rest mesh is carried along by the hips' travel: the walk itself goes further than the height.
        travel = joints[roles["Hips"]] - skeleton.joints[roles["Hips"]]
        vertices = linear_blend_skinning(rig.mesh.vertices, rig.weights, transforms)
        assert np.linalg.norm(vertices - travel - rig.mesh.vertices, axis=1).max() < height, key
        for side in ("Left", "Right"):
            # The capture lifts a knee to within 1% of its leg's length of the hips at 6.2 s.
            top = joints[roles["Hips"], 1] + knee_rise * height
            assert joints[roles[side + "Foot"], 1] < joints[roles[side + "Leg"], 1] < top, (key, side)
    forward = hips[-1] - hips[0]
    assert forward[2] > 0.5 * height and abs(forward[0]) < 0.5 * forward[2]


@requires_shared
@pytest.mark.parametrize("name", HUMANOIDS)
def test_the_jumps_t_pose_frame_puts_every_humanoid_in_a_t_pose(name: str) -> None:
    """Frame 0 of the jump is a T-pose (arms 5° down): A-posed rigs raise their arms to it."""
    skeleton = artist_rig(name).skeleton
    roles = {role: joint for joint, role in humanoid_roles(skeleton.joints, skeleton.parents).items()}
    transforms = posed(skeleton, retarget(read_bvh(MOTION / "cmu_01_01_jump.bvh"), skeleton), 0)
    positions = transforms[:, :3, 3] + np.einsum("jab,jb->ja", transforms[:, :3, :3], skeleton.joints)
    for side, sign in (("Left", 1), ("Right", -1)):
        arm = positions[roles[side + "ForeArm"]] - positions[roles[side + "Arm"]]
        thigh = positions[roles[side + "Leg"]] - positions[roles[side + "UpLeg"]]
        assert sign * arm[0] > np.cos(np.radians(10)) * np.linalg.norm(arm)
        assert -thigh[1] > np.cos(np.radians(10)) * np.linalg.norm(thigh)


def bend(positions: np.ndarray, joints: tuple[int, int, int]) -> np.ndarray:
    """`(K,)` degrees between the bone into the middle joint and the bone out of it, in each key."""
    into, out = positions[:, joints[1]] - positions[:, joints[0]], positions[:, joints[2]] - positions[:, joints[1]]
    cosine = (into * out).sum(axis=1) / np.linalg.norm(into, axis=1) / np.linalg.norm(out, axis=1)
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


@requires_shared
@pytest.mark.parametrize("name", HUMANOIDS)
def test_knees_and_elbows_bend_as_the_captures_whatever_the_rest_poses(name: str) -> None:
    skeleton = artist_rig(name).skeleton
    roles = {role: joint for joint, role in humanoid_roles(skeleton.joints, skeleton.parents).items()}
    motion = read_bvh(WALK)
    sources = motion_roles(motion)
    clip = retarget(motion, skeleton)
    _, captured = forward_kinematics(motion.parents, *resampled(motion, clip.times))
    transforms = np.array([posed(skeleton, clip, key) for key in range(len(clip.times))])
    positions = transforms[..., :3, 3] + np.einsum("kjab,jb->kja", transforms[..., :3, :3], skeleton.joints)
    limbs = [(side + "UpLeg", side + "Leg", side + "Foot") for side in ("Left", "Right")]
    limbs += [(side + "Arm", side + "ForeArm", side + "Hand") for side in ("Left", "Right")]
    limbs = [limb for limb in limbs if all(role in roles for role in limb)]
    assert len(limbs) >= 2
    for limb in limbs:
        rig_bend = bend(positions, tuple(roles[role] for role in limb))
        capture_bend = bend(captured, tuple(sources[role] for role in limb))
        assert capture_bend.max() > 30  # the walk bends it
        assert np.abs(rig_bend - capture_bend).max() < 1.0, limb


def turned(motion: Motion, turn: Rotation) -> Motion:
    """`motion` as a file in other axes would hold it: everything turned by `turn`, each joint's
    channels rewritten as positions (the root) and Z, Y, X rotations."""
    rotations, translations = motion.local_pose()
    local = turn * Rotation.from_quat(rotations.reshape(-1, 4)) * turn.inv()
    angles = local.as_euler("ZYX", degrees=True).reshape(*rotations.shape[:2], 3)
    offsets = turn.apply(motion.offsets)
    moved = turn.apply(translations[:, 0] - motion.offsets[0])
    frames = np.concatenate([moved, angles.reshape(len(angles), -1)], axis=1)
    channels = tuple(("Xposition", "Yposition", "Zposition") * (j == 0) + ("Zrotation", "Yrotation", "Xrotation")
                     for j in range(len(motion.names)))
    return Motion(motion.names, motion.parents, offsets, channels, frames, motion.frame_time)


@requires_shared
@pytest.mark.parametrize("turn", [Rotation.from_euler("x", 90, degrees=True),
                                  Rotation.from_euler("y", 130, degrees=True)],
                         ids=["z_up", "facing_elsewhere"])
def test_a_clip_in_other_axes_plays_as_the_original(turn: Rotation) -> None:
    """A Z-up capture, or one whose actor faces another way, makes the same animation."""
    skeleton = artist_rig("khronos_CesiumMan").skeleton
    original = retarget(read_bvh(WALK), skeleton)
    other = retarget(turned(read_bvh(WALK), turn), skeleton)
    np.testing.assert_allclose(np.abs((original.rotations * other.rotations).sum(axis=2)), 1.0, atol=1e-6)
    np.testing.assert_allclose(other.translations, original.translations, atol=1e-6)


@requires_shared
def test_a_skeleton_that_is_no_humanoid_is_refused() -> None:
    skeleton, _ = read_rignet(RIGGED / "khronos_Fox_rig.txt")
    with pytest.raises(RigcliError, match="humanoid"):
        retarget(read_bvh(WALK), skeleton)


def rig_command(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rigcli.cli.rig", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def assert_one_error_line_and_no_output(result: subprocess.CompletedProcess, folder: Path, *words: str) -> None:
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and all(word in errors[0] for word in words), result.stderr
    assert not [p for p in folder.iterdir() if p.suffix != ".bvh"]


@requires_shared
def test_rig_refuses_a_malformed_bvh_before_the_work_and_writes_nothing(tmp_path: Path) -> None:
    clip = tmp_path / "broken.bvh"
    clip.write_text(TWO_JOINTS.replace("Frames: 2", "Frames: 5"))
    result = rig_command(RIGGED / "khronos_CesiumMan.obj", "--motion", clip, "-o", tmp_path / "out.glb")
    assert_one_error_line_and_no_output(result, tmp_path, "broken.bvh", "5 frames")


@requires_shared
def test_rig_refuses_a_clip_that_is_no_humanoids(tmp_path: Path) -> None:
    clip = tmp_path / "legs.bvh"
    clip.write_text(TWO_JOINTS)
    result = rig_command(RIGGED / "khronos_CesiumMan.obj", "--motion", clip, "-o", tmp_path / "out.glb")
    assert_one_error_line_and_no_output(result, tmp_path, "not a humanoid", "LeftUpLeg")


@requires_shared
def test_rig_refuses_motion_on_a_rig_that_is_no_humanoid(tmp_path: Path) -> None:
    result = rig_command(RIGGED / "khronos_Fox.obj", "--skeleton", RIGGED / "khronos_Fox_rig.txt",
                         "--motion", WALK,
                         "-o", tmp_path / "fox.glb", "--skeleton-only", tmp_path / "fox_rig.txt")
    assert_one_error_line_and_no_output(result, tmp_path, "--motion", "humanoid")


@requires_shared
def test_motion_and_the_demo_clip_together_are_a_usage_error(tmp_path: Path) -> None:
    result = rig_command(RIGGED / "khronos_CesiumMan.obj", "--motion", WALK, "--demo-animation",
                         "-o", tmp_path / "a.glb")
    assert result.returncode == 2 and "--demo-animation" in result.stderr and not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def walking_man(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """CesiumMan, rigged to its own skeleton with the walk, in every animated format."""
    folder = tmp_path_factory.mktemp("walk")
    result = rig_command(RIGGED / "khronos_CesiumMan.obj", "--skeleton", RIGGED / "khronos_CesiumMan_rig.txt",
                         "--motion", WALK,
                         *(f"-o{folder / name}" for name in ("man.glb", "man.gltf", "man.fbx")))
    assert result.returncode == 0, result.stderr
    return folder


@requires_shared
@pytest.mark.slow
def test_the_glb_carries_the_walk_as_the_clip_says(walking_man: Path) -> None:
    gltf = pygltflib.GLTF2().load(str(walking_man / "man.glb"))
    (animation,) = gltf.animations
    assert animation.name == "cmu_131_01_walk"
    skeleton = artist_rig("khronos_CesiumMan").skeleton
    hips = next(j for j, role in humanoid_roles(skeleton.joints, skeleton.parents).items() if role == "Hips")
    paths = [(gltf.nodes[c.target.node].name, c.target.path) for c in animation.channels]
    assert [name for name, path in paths if path == "translation"] == [skeleton.names[hips]]
    assert sum(path == "rotation" for _, path in paths) >= 15
    keys = gltf.accessors[animation.samplers[0].input]
    assert keys.count == 200 and keys.max[0] == pytest.approx(199 / 30, abs=1e-4)
    assert (walking_man / "man.gltf").is_file() and (walking_man / "man.fbx").is_file()


@requires_shared
@requires_rigcheck
@pytest.mark.slow
@pytest.mark.parametrize("name", ["man.glb", "man.fbx"])
def test_the_walking_rig_passes_rigcheck(walking_man: Path, name: str, tmp_path: Path) -> None:
    assert_rigcheck_passes(walking_man / name, tmp_path / "report")


def walking_artist_rig(folder: Path) -> tuple[Rig, Clip, np.ndarray]:
    """CesiumMan with its artist's rig and the walk, written to `folder` as man.glb and man.fbx; and
    the vertices the rig's LBS gives at 2 s and 6 s (the written four strongest weights)."""
    rig = artist_rig("khronos_CesiumMan")
    clip = retarget(read_bvh(WALK), rig.skeleton)
    for name in ("man.glb", "man.fbx"):
        write_rig(folder / name, rig, motion=clip)
    index, top = top_k_weights(rig.dense_weights(), 4)
    weights = np.zeros(rig.weights.shape)
    np.put_along_axis(weights, index, top, axis=1)
    expected = [linear_blend_skinning(rig.mesh.vertices, weights, posed(rig.skeleton, clip, key)) for key in (60, 180)]
    return rig, clip, np.array(expected)


@requires_shared
@requires_rigcheck
@pytest.mark.slow
def test_three_plays_the_walk_as_the_rig_poses_it(tmp_path: Path) -> None:
    rig, clip, expected = walking_artist_rig(tmp_path)
    result = subprocess.run(["node", str(Path(__file__).parent / "three_play.mjs"), str(RIGCHECK_HOME),
                             str(tmp_path / "man.glb"), "2,6"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    played = json.loads(result.stdout)
    assert played["clip"] == "cmu_131_01_walk" and played["duration"] == pytest.approx(clip.times[-1])
    diagonal = np.linalg.norm(np.ptp(rig.mesh.vertices, axis=0))
    for frame, vertices in zip(played["frames"], expected):
        assert np.linalg.norm(vertices - rig.mesh.vertices, axis=1).max() > 0.1 * diagonal  # it moved
        assert np.linalg.norm(np.array(frame) - vertices, axis=1).max() < 1e-5 * diagonal


@requires_shared
@requires_rigcheck
@pytest.mark.slow
@pytest.mark.parametrize("name, fps", [("man.glb", 24), ("man.fbx", 30)])  # Blender's glTF keys at its 24 fps
def test_blender_plays_the_walk_as_the_rig_poses_it(tmp_path: Path, name: str, fps: int) -> None:
    rig, _, expected = walking_artist_rig(tmp_path)
    diagonal = np.linalg.norm(np.ptp(rig.mesh.vertices, axis=0))
    for seconds, vertices in zip((2, 6), expected):
        played = blender_pose(tmp_path / name, {"frame": seconds * fps}, tmp_path / f"{seconds}.npy")
        assert np.linalg.norm(played - vertices @ Y_UP_TO_BLENDER[:3, :3].T, axis=1).max() < 1e-5 * diagonal


@requires_shared
@pytest.mark.slow
def test_rig_batch_plays_the_clip_on_its_humanoids_and_fails_the_others(tmp_path: Path) -> None:
    inputs, skeletons, out = tmp_path / "in", tmp_path / "skeletons", tmp_path / "out"
    for folder in (inputs, skeletons):
        folder.mkdir()
    for name in ("khronos_CesiumMan", "khronos_Fox"):
        shutil.copy(RIGGED / f"{name}.obj", inputs)
        shutil.copy(RIGGED / f"{name}_rig.txt", skeletons)
    result = subprocess.run(
        [sys.executable, "-m", "rigcli.cli.batch", str(inputs), "-o", str(out), "--skeletons", str(skeletons),
         "--workers", "1", "--motion", str(WALK), "--report", str(tmp_path / "report.json")],
        capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 1, result.stderr
    files = {Path(entry["input"]).stem: entry for entry in json.loads((tmp_path / "report.json").read_text())["files"]}
    assert files["khronos_CesiumMan"]["status"] == "ok" and files["khronos_Fox"]["status"] == "failed"
    assert "humanoid" in files["khronos_Fox"]["error"]
    assert sorted(p.name for p in out.iterdir()) == ["khronos_CesiumMan.glb"]
    (animation,) = pygltflib.GLTF2().load(str(out / "khronos_CesiumMan.glb")).animations
    assert animation.name == "cmu_131_01_walk"
