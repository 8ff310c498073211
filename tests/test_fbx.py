"""The FBX writer, read back by ufbx (in a child process) and posed in Blender against the GLB."""

from __future__ import annotations

import io
import json
import os
import pickle
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, Slerp
from trimesh.visual.material import PBRMaterial

from conftest import RIGGED, assert_rigcheck_passes, requires_rigcheck, requires_shared
from rigcli.errors import RigcliError
from rigcli.export.animation import demo_clip
from rigcli.export.fbx import write_fbx
from rigcli.export.glb import unit_normals, write_glb
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.rig import Mesh, Rig, Skeleton, top_k_weights
from rigcli.skinning.lbs import linear_blend_skinning, pose_transforms

TESTS = Path(__file__).resolve().parent
# rigcheck's Python with bpy, installed by its check.sh on first use
RIGCHECK_HOME = Path(os.environ.get("RIGCHECK_HOME", Path.home() / ".cache" / "rigcheck"))
BLENDER_PYTHON = RIGCHECK_HOME / ".venv" / "bin" / "python"
# Blender's world is Z-up: the rig's (x, y, z) shows as (x, -z, y), for glTF and for our Y-up FBX alike.
Y_UP_TO_BLENDER = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def branching_rig() -> Rig:
    """A textured trunk and a vertex-coloured ball on a forked skeleton; every vertex weighs all joints."""
    rng = np.random.default_rng(0)
    trunk = trimesh.creation.cylinder(radius=0.2, height=2.0, sections=12)
    trunk.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # along y
    texture = Image.fromarray(rng.integers(0, 256, (16, 8, 3), dtype=np.uint8))
    material = PBRMaterial(name="bark", baseColorTexture=texture, baseColorFactor=[255, 128, 0, 255])
    trunk.visual = trimesh.visual.TextureVisuals(uv=rng.random((len(trunk.vertices), 2)), material=material)
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    ball.apply_translation([0.0, 1.3, 0.0])
    colors = rng.integers(0, 256, (len(ball.vertices), 4))
    ball.visual = trimesh.visual.ColorVisuals(ball, vertex_colors=colors)
    mesh = Mesh.from_parts([trunk, ball], "tree")
    joints = np.array([[0, -1, 0], [0, 0, 0], [0.1, 0.8, 0], [-0.1, 0.8, 0.05], [0.1, 1.3, 0.0]], float)
    parents = np.array([-1, 0, 1, 1, 2])
    skeleton = Skeleton(joints, parents, ["root", "spine", "left", "right", "top"])
    distance = np.linalg.norm(mesh.vertices[:, None] - joints[None], axis=2)
    weights = np.exp(-((distance / 0.5) ** 2))
    return Rig(mesh, skeleton, weights / weights.sum(axis=1, keepdims=True))


def cesium_man() -> Rig:
    """CesiumMan's textured original as loaded, weighted as the nearest vertex of its rig file's OBJ."""
    obj = trimesh.load(RIGGED / "khronos_CesiumMan.obj", process=False)
    skeleton, weights = read_rignet(RIGGED / "khronos_CesiumMan_rig.txt", len(obj.vertices))
    mesh = load_mesh(RIGGED / "khronos_CesiumMan.glb")
    distance, nearest = cKDTree(obj.vertices).query(mesh.vertices)
    assert distance.max() < 1e-5
    return Rig(mesh, skeleton, weights[nearest])


def matrix(ufbx_matrix) -> np.ndarray:
    m = np.eye(4)
    columns = (ufbx_matrix.c0, ufbx_matrix.c1, ufbx_matrix.c2, ufbx_matrix.c3)
    m[:3] = np.array([[c.x, c.y, c.z] for c in columns]).T
    return m


def keeper() -> Callable:
    """For a child process reading with ufbx: a function that returns its argument and keeps it alive.

    ufbx 0.0.5's wrappers are freed while still in use unless referenced, and freeing the scene
    crashes, so a reader holds every wrapper this way and leaves through `leave_with`.
    """
    held: list = []

    def hold(wrapper):
        held.append(wrapper)
        return wrapper

    return hold


def leave_with(out: dict) -> None:
    """End a ufbx child process: `out` pickled to stdout, then exit without freeing the scene."""
    sys.stdout.buffer.write(pickle.dumps(out))
    sys.stdout.flush()
    os._exit(0)


def read_back(path: str) -> None:
    """Child process: what ufbx reads from the file, pickled to stdout, as stored (no axis conversion)."""
    import ufbx

    hold = keeper()
    scene = hold(ufbx.load_file(path, strict=True))  # fail on what ufbx would otherwise repair or skip
    settings = hold(scene.settings)
    axes = hold(settings.axes)
    out = {
        "unit_meters": settings.unit_meters,
        "axes": (axes.right.name, axes.up.name, axes.front.name),
        "warnings": len(hold(hold(scene.metadata).warnings)),
        "bones": {},
        "clusters": {},
        "materials": [],
    }
    nodes = hold(scene.nodes)
    for i in range(len(nodes)):
        node = hold(nodes[i])
        if hold(node.bone) is not None:
            parent = hold(node.parent)
            bone_parent = parent.name if parent is not None and hold(parent.bone) is not None else None
            out["bones"][node.name] = {"parent": bone_parent, "world": matrix(hold(node.node_to_world))}
    poses = hold(scene.poses)
    out["bind_pose"] = {}
    for i in range(len(poses)):
        bone_poses = hold(hold(poses[i]).bone_poses)
        for k in range(len(bone_poses)):
            bone_pose = hold(bone_poses[k])
            out["bind_pose"][hold(bone_pose.bone_node).name] = matrix(hold(bone_pose.bone_to_world))
    meshes = hold(scene.meshes)
    (mesh,) = [hold(meshes[i]) for i in range(len(meshes))]
    out["mesh_to_world"] = matrix(hold(hold(hold(mesh.instances)[0]).geometry_to_world))
    out["vertices"] = np.array(memoryview(hold(mesh.vertices)), np.float64)
    out["corners"] = np.fromiter(hold(mesh.vertex_indices), np.int64)
    out["face_sizes"] = np.array(memoryview(hold(mesh.faces)), np.int64)[:, 1]
    out["face_material"] = np.fromiter(hold(mesh.face_material), np.int64)
    for key, name in (("normals", "vertex_normal"), ("uv", "vertex_uv"), ("colors", "vertex_color")):
        attribute = hold(getattr(mesh, name))
        values = np.array(memoryview(hold(attribute.values)), np.float64)
        out[key] = values[np.fromiter(hold(attribute.indices), np.int64)] if attribute.exists else None
    skins = hold(mesh.skin_deformers)
    out["skins"] = len(skins)
    clusters = hold(hold(skins[0]).clusters)
    for i in range(len(clusters)):
        cluster = hold(clusters[i])
        out["clusters"][hold(cluster.bone_node).name] = {
            "vertices": np.fromiter(hold(cluster.vertices), np.int64),
            "weights": np.fromiter(hold(cluster.weights), np.float64),
            "geometry_to_bone": matrix(hold(cluster.geometry_to_bone)),
            "bind_to_world": matrix(hold(cluster.bind_to_world)),
        }
    materials = hold(mesh.materials)
    for i in range(len(materials)):
        material = hold(materials[i])
        base = hold(hold(material.pbr).base_color)
        texture = hold(base.texture)
        content = texture.content if texture is not None else None
        out["materials"].append((material.name, np.array(base.value_vec4), content))
    leave_with(out)


def read_clip(path: str, times: str) -> None:
    """Child process: the file's animation stacks (name, start, stop in seconds) and each bone's local
    rotation (x, y, z, w) and translation at each of the comma-separated `times`, pickled to stdout."""
    import ufbx

    hold = keeper()
    scene = hold(ufbx.load_file(path, strict=True))
    stack_list = hold(scene.anim_stacks)
    stacks = [hold(stack_list[i]) for i in range(len(stack_list))]
    out = {"stacks": [(stack.name, stack.time_begin, stack.time_end) for stack in stacks], "bones": {}}
    anim = hold(stacks[0].anim)
    nodes = hold(scene.nodes)
    for i in range(len(nodes)):
        node = hold(nodes[i])
        if hold(node.bone) is None:
            continue
        transforms = [hold(ufbx.evaluate_transform(anim, node, float(t))) for t in times.split(",")]
        out["bones"][node.name] = [((r := hold(t.rotation)).x, r.y, r.z, r.w, (v := hold(t.translation)).x, v.y, v.z)
                                   for t in transforms]
    leave_with(out)


def ufbx_read(path: Path, reader: str = "read_back", *args: str) -> dict:
    code = f"import sys; from test_fbx import {reader}; {reader}(*sys.argv[1:])"
    child = subprocess.run(
        [sys.executable, "-c", code, str(path), *args], capture_output=True, cwd=TESTS, timeout=120
    )
    assert child.returncode == 0, child.stderr.decode(errors="replace")
    return pickle.loads(child.stdout)


def check_round_trip(rig: Rig, read: dict, max_influences: int) -> None:
    """Every joint, parent, vertex, triangle, normal, UV and skin weight as written (1e-5)."""
    skeleton = rig.skeleton
    assert read["unit_meters"] == 1.0 and read["warnings"] == 0
    assert read["axes"] == ("POSITIVE_X", "POSITIVE_Y", "POSITIVE_Z")
    assert set(read["bones"]) == set(skeleton.names)
    for name, joint, parent in zip(skeleton.names, skeleton.joints, skeleton.parents):
        bone = read["bones"][name]
        assert bone["parent"] == (skeleton.names[parent] if parent >= 0 else None)
        np.testing.assert_allclose(bone["world"][:3, :3], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(bone["world"][:3, 3], joint, atol=1e-5)
        np.testing.assert_allclose(read["bind_pose"][name], bone["world"], atol=1e-12)
    np.testing.assert_allclose(read["mesh_to_world"], np.eye(4), atol=1e-12)

    np.testing.assert_allclose(read["vertices"], rig.mesh.vertices, atol=1e-5)
    assert (read["face_sizes"] == 3).all()
    np.testing.assert_array_equal(read["corners"], rig.mesh.faces.reshape(-1))
    parts = rig.mesh.parts
    normals = np.concatenate([unit_normals(part) for part in parts])
    np.testing.assert_allclose(read["normals"], normals[rig.mesh.faces.reshape(-1)], atol=1e-6)

    assert read["skins"] == 1 and set(read["clusters"]) == set(skeleton.names)
    stored = np.zeros(rig.weights.shape)
    for j, name in enumerate(skeleton.names):
        cluster = read["clusters"][name]
        stored[cluster["vertices"], j] = cluster["weights"]
        np.testing.assert_allclose(cluster["bind_to_world"], read["bones"][name]["world"], atol=1e-12)
        bind = cluster["geometry_to_bone"] @ cluster["bind_to_world"]
        np.testing.assert_allclose(bind, np.eye(4), atol=1e-12)
    index, top = top_k_weights(rig.dense_weights(), max_influences)
    expected = np.zeros(rig.weights.shape)
    np.put_along_axis(expected, index, top, axis=1)
    np.testing.assert_allclose(stored, expected, atol=1e-5)


@pytest.mark.parametrize("max_influences", [4, 2])
def test_ufbx_reads_back_joints_weights_and_mesh(tmp_path, max_influences):
    rig = branching_rig()
    path = tmp_path / "tree.fbx"
    write_fbx(path, rig, max_influences)
    read = ufbx_read(path)
    check_round_trip(rig, read, max_influences)

    trunk, ball = rig.mesh.parts
    uv = np.concatenate([trunk.visual.uv, np.zeros((len(ball.vertices), 2))])
    np.testing.assert_allclose(read["uv"], uv[rig.mesh.faces.reshape(-1)], atol=1e-12)
    colors = np.concatenate([np.full((len(trunk.vertices), 4), 255), ball.visual.vertex_colors]) / 255
    np.testing.assert_allclose(read["colors"], colors[rig.mesh.faces.reshape(-1)], atol=1e-12)
    # the untextured ball gets a default material, so every polygon has one
    (bark_name, bark_color, content), (default_name, _, no_texture) = read["materials"]
    assert (bark_name, default_name, no_texture) == ("bark", "default", None)
    np.testing.assert_allclose(bark_color, [1.0, 128 / 255, 0.0, 1.0], atol=1e-6)
    embedded = np.asarray(Image.open(io.BytesIO(content)))
    np.testing.assert_array_equal(embedded, np.asarray(trunk.visual.material.baseColorTexture))
    face_material = np.repeat([0, 1], [len(trunk.faces), len(ball.faces)])
    np.testing.assert_array_equal(read["face_material"], face_material)


def test_demo_clip_reads_back_at_every_key(tmp_path):
    rig = branching_rig()
    path = tmp_path / "tree.fbx"
    write_fbx(path, rig, demo_animation=True)
    times, rotations = demo_clip(rig.skeleton.joints, rig.skeleton.parents)
    between = (times[:-1] + times[1:]) / 2
    read = ufbx_read(path, "read_clip", ",".join(map(str, [*times, *between])))
    assert read["stacks"] == [("demo", 0.0, times[-1])]
    offsets = rig.skeleton.joints - np.where((rig.skeleton.parents >= 0)[:, None],
                                             rig.skeleton.joints[rig.skeleton.parents], 0.0)
    for j, name in enumerate(rig.skeleton.names):
        values = np.array(read["bones"][name])
        at_keys, halfway = values[: len(times)], values[len(times):]
        # the same rotation, up to the quaternion's sign, at every key; the rest offset throughout
        np.testing.assert_allclose(np.abs(np.sum(at_keys[:, :4] * rotations[:, j], axis=1)), 1, atol=1e-6)
        np.testing.assert_allclose(values[:, 4:], np.broadcast_to(offsets[j], (len(values), 3)), atol=1e-6)
        # between keys, linear Euler curves stay within a degree of the glTF clip's spherical blend
        slerped = [Slerp(times[k:k + 2], Rotation.from_quat(rotations[k:k + 2, j]))(t).as_quat()
                   for k, t in enumerate(between)]
        gap = Rotation.from_quat(halfway[:, :4]).inv() * Rotation.from_quat(slerped)
        assert np.degrees(gap.magnitude()).max() < 1.0
    assert np.ptp(np.array(read["bones"]["top"])[:, :4], axis=0).max() > 0.1  # the clip does move


def test_untextured_mesh_without_materials(tmp_path):
    rig = branching_rig()
    rig = Rig(Mesh.from_arrays(rig.mesh.vertices, rig.mesh.faces, "plain"), rig.skeleton, rig.weights)
    path = tmp_path / "plain.fbx"
    write_fbx(path, rig)
    read = ufbx_read(path)
    check_round_trip(rig, read, 4)
    assert read["uv"] is read["colors"] is None and read["materials"] == []


def test_rejects_no_influences_and_a_failed_write_leaves_no_file(tmp_path):
    with pytest.raises(ValueError):
        write_fbx(tmp_path / "zero.fbx", branching_rig(), 0)
    with pytest.raises(RigcliError):
        write_fbx(tmp_path / "missing" / "tree.fbx", branching_rig())
    assert list(tmp_path.iterdir()) == []


@requires_shared
def test_textured_original_keeps_its_texture(tmp_path):
    rig = cesium_man()
    path = tmp_path / "cesium.fbx"
    write_fbx(path, rig)
    check_round_trip(rig, ufbx_read(path), 4)
    # rigcli's own FBX reader gets the same UVs and texture pixels back
    (original,) = rig.mesh.parts
    (written,) = load_mesh(path).parts
    np.testing.assert_allclose(written.vertices, original.vertices, atol=1e-6)
    np.testing.assert_allclose(written.visual.uv, original.visual.uv, atol=1e-6)
    pixels = [np.asarray(part.visual.material.baseColorTexture) for part in (written, original)]
    np.testing.assert_array_equal(*pixels)


def pose_deltas(skeleton: Skeleton, posed: dict[int, np.ndarray], degrees: float = 40.0) -> np.ndarray:
    """World-space deltas (J,4,4): each posed joint turns about its rest position, carrying its subtree."""
    deltas = np.tile(np.eye(4), (len(skeleton), 1, 1))
    for joint in skeleton.topological_order():
        own = np.eye(4)
        if joint in posed:
            angle, axis, pivot = np.radians(degrees), posed[joint], skeleton.joints[joint]
            own = trimesh.transformations.rotation_matrix(angle, axis, pivot)
        parent = skeleton.parents[joint]
        deltas[joint] = (deltas[parent] if parent >= 0 else np.eye(4)) @ own
    return deltas


def blender_pose(path: Path, poses: list | dict, out: Path) -> np.ndarray:
    """Blender's deformed vertices (world) for `path` with the bones posed by world-space deltas
    `[name, 4x4 list]`, or played to a frame of its own animation `{"frame": F}` (see blender_pose.py)."""
    spec = out.with_suffix(".json")
    spec.write_text(json.dumps(poses))
    result = subprocess.run(
        [str(BLENDER_PYTHON), str(TESTS / "blender_pose.py"), str(path), str(spec), str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return np.load(out)


@pytest.mark.slow
@requires_rigcheck
@pytest.mark.parametrize("model", ["tree", pytest.param("cesium", marks=requires_shared)])
def test_blender_poses_fbx_like_glb(tmp_path, model):
    rig = branching_rig() if model == "tree" else cesium_man()
    fbx, glb = tmp_path / f"{model}.fbx", tmp_path / f"{model}.glb"
    write_fbx(fbx, rig)
    write_glb(glb, rig)
    report = assert_rigcheck_passes(fbx, tmp_path / "report")  # also installs rigcheck's Blender
    assert report.count("PASS") == 1 and "FAIL" not in report, report

    skeleton = rig.skeleton
    busiest = np.argsort(-rig.dense_weights().sum(axis=0), kind="stable")[:3]
    posed = dict(zip(busiest.tolist(), np.eye(3)))
    deltas = pose_deltas(skeleton, posed)
    order = [j for j in skeleton.topological_order() if j in posed]  # parents before children
    to_blender = [[skeleton.names[j], (Y_UP_TO_BLENDER @ deltas[j] @ Y_UP_TO_BLENDER.T).tolist()] for j in order]
    from_fbx = blender_pose(fbx, to_blender, tmp_path / "fbx.npy")
    from_glb = blender_pose(glb, to_blender, tmp_path / "glb.npy")

    # linear blend skinning of the rig itself (bind = joint translations, so each joint moves by its delta)
    index, top = top_k_weights(rig.dense_weights(), 4)
    homogeneous = np.column_stack([rig.mesh.vertices, np.ones(len(rig.mesh.vertices))])
    blended = np.einsum("vk,vkij->vij", top, deltas[index])
    expected = np.einsum("vij,vj->vi", blended, homogeneous) @ Y_UP_TO_BLENDER.T
    diagonal = np.linalg.norm(np.ptp(rig.mesh.vertices, axis=0))
    rest = homogeneous[:, :3] @ Y_UP_TO_BLENDER[:3, :3].T
    assert np.linalg.norm(expected[:, :3] - rest, axis=1).max() > 0.05 * diagonal  # the pose moves it
    for deformed in (from_fbx, from_glb):
        assert deformed.shape == (len(rig.mesh.vertices), 3)
        assert np.linalg.norm(deformed - expected[:, :3], axis=1).max() < 1e-5 * diagonal + 1e-6
    assert np.linalg.norm(from_fbx - from_glb, axis=1).max() < 1e-5 * diagonal + 1e-6


@pytest.mark.slow
@requires_rigcheck
def test_blender_plays_the_fbx_demo_clip(tmp_path):
    rig = branching_rig()
    path = tmp_path / "tree.fbx"
    write_fbx(path, rig, demo_animation=True)
    times, rotations = demo_clip(rig.skeleton.joints, rig.skeleton.parents)
    index, top = top_k_weights(rig.dense_weights(), 4)
    weights = np.zeros(rig.weights.shape)
    np.put_along_axis(weights, index, top, axis=1)
    diagonal = np.linalg.norm(np.ptp(rig.mesh.vertices, axis=0))
    for key in (3, 9):  # 0.25 s and 0.75 s: frames 6 and 18 at the file's 24 frames a second
        frame = round(times[key] * 24)
        played = blender_pose(path, {"frame": frame}, tmp_path / f"frame{frame}.npy")
        transforms = pose_transforms(rig.skeleton, Rotation.from_quat(rotations[key]).as_matrix())
        expected = linear_blend_skinning(rig.mesh.vertices, weights, transforms) @ Y_UP_TO_BLENDER[:3, :3].T
        rest = rig.mesh.vertices @ Y_UP_TO_BLENDER[:3, :3].T
        assert np.linalg.norm(expected - rest, axis=1).max() > 0.02 * diagonal  # the clip moves it
        assert np.linalg.norm(played - expected, axis=1).max() < 1e-5 * diagonal
