from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh
from PIL import Image
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from trimesh.visual.material import PBRMaterial, SimpleMaterial

from conftest import RIGGED, assert_rigcheck_passes, requires_rigcheck, requires_shared
from rigcli.export.animation import demo_clip
from rigcli.export.glb import influences, write_glb
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.rig import Mesh, Rig, Skeleton, top_k_weights
from rigcli.skinning.lbs import linear_blend_skinning, pose_transforms

MANNEQUIN_RIG = Path(__file__).resolve().parents[1] / "examples" / "mannequin_rig.txt"

DTYPES = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read_accessor(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    data = gltf.binary_blob() or gltf.get_data_from_buffer_uri(gltf.buffers[0].uri)
    width = WIDTHS[accessor.type]
    array = np.frombuffer(
        data, DTYPES[accessor.componentType], accessor.count * width, view.byteOffset + accessor.byteOffset
    )
    return array.reshape(accessor.count, width)


def chain_rig(joint_count: int) -> Rig:
    """A tube and a ball (two parts, one stray vertex) skinned smoothly to a chain of joints along z."""
    tube = trimesh.creation.cylinder(radius=0.2, height=2.0, sections=12)
    tube = trimesh.Trimesh(np.vstack([tube.vertices, [[0.0, 0.0, 0.5]]]), tube.faces, process=False)
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    ball.apply_translation([0.0, 0.0, 1.3])
    mesh = Mesh.from_parts([tube, ball], "chain")
    joints = np.zeros((joint_count, 3)) + [0.0, 0.1, 0.0]
    joints[:, 2] = np.linspace(-1.0, 1.3, joint_count)
    skeleton = Skeleton(joints, np.arange(joint_count) - 1, [f"bone{i}" for i in range(joint_count)])
    distance = np.linalg.norm(mesh.vertices[:, None] - joints[None], axis=2)
    # Far joints get no weight, so some vertices have fewer influences than the file has slots.
    weights = np.exp(-((distance / 0.4) ** 2)) * (distance < 0.6)
    return Rig(mesh, skeleton, weights / weights.sum(axis=1, keepdims=True))


def world_positions(gltf: pygltflib.GLTF2, joint_nodes: list[int]) -> np.ndarray:
    """Compose node translations down the scene (the writer's nodes carry no rotation or scale)."""
    world = {}
    stack = [(node, np.zeros(3)) for node in gltf.scenes[gltf.scene].nodes]
    while stack:
        index, parent = stack.pop()
        node = gltf.nodes[index]
        assert node.rotation is None and node.scale is None and node.matrix is None
        world[index] = parent + (node.translation or [0.0, 0.0, 0.0])
        stack += [(child, world[index]) for child in node.children]
    return np.array([world[j] for j in joint_nodes])


@pytest.mark.parametrize("joint_count, max_influences, suffix", [(6, 4, ".glb"), (300, 6, ".gltf")])
def test_round_trip(tmp_path, joint_count, max_influences, suffix):
    rig = chain_rig(joint_count)
    path = tmp_path / f"chain{suffix}"
    write_glb(path, rig, max_influences)
    gltf = pygltflib.GLTF2.load(path)

    assert gltf.asset.generator == "rigcli"
    skin = gltf.skins[0]
    assert [gltf.nodes[j].name for j in skin.joints] == list(rig.skeleton.names)
    assert skin.skeleton == skin.joints[rig.skeleton.root]
    world = world_positions(gltf, skin.joints)
    np.testing.assert_allclose(world, rig.skeleton.joints, atol=1e-12)

    ibm = read_accessor(gltf, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    bind = np.tile(np.eye(4), (joint_count, 1, 1))
    bind[:, :3, 3] = world
    np.testing.assert_allclose(bind @ ibm, np.tile(np.eye(4), (joint_count, 1, 1)), atol=1e-5)

    (mesh_node,) = [node for node in gltf.nodes if node.mesh is not None]
    assert gltf.nodes.index(mesh_node) in gltf.scenes[0].nodes
    assert mesh_node.skin == 0 and mesh_node.translation is mesh_node.rotation is mesh_node.matrix is None

    primitives = gltf.meshes[mesh_node.mesh].primitives
    assert len(primitives) == len(rig.mesh.parts)
    positions, faces, stored = [], [], np.zeros(rig.weights.shape)
    offset = 0
    for primitive in primitives:
        attributes = primitive.attributes
        part_positions = read_accessor(gltf, attributes.POSITION)
        accessor = gltf.accessors[attributes.POSITION]
        np.testing.assert_array_equal(accessor.min, part_positions.min(axis=0))
        np.testing.assert_array_equal(accessor.max, part_positions.max(axis=0))
        normals = read_accessor(gltf, attributes.NORMAL)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
        faces.append(read_accessor(gltf, primitive.indices).reshape(-1, 3) + offset)
        rows = np.arange(offset, offset + len(part_positions))[:, None]
        for n in range(-(-max_influences // 4)):
            joints = read_accessor(gltf, getattr(attributes, f"JOINTS_{n}"))
            weights = read_accessor(gltf, getattr(attributes, f"WEIGHTS_{n}"))
            assert joints.dtype == (np.uint8 if joint_count <= 256 else np.uint16)
            assert (joints[weights == 0] == 0).all()
            np.add.at(stored, (np.broadcast_to(rows, joints.shape), joints), weights)
        positions.append(part_positions)
        offset += len(part_positions)
    np.testing.assert_allclose(np.concatenate(positions), rig.mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(np.concatenate(faces), rig.mesh.faces)
    assert np.abs(stored.sum(axis=1) - 1.0).max() <= 2**-25

    index, top = top_k_weights(rig.weights, max_influences)
    expected = np.zeros(rig.weights.shape)
    np.put_along_axis(expected, index, top, axis=1)
    np.testing.assert_allclose(stored, expected, atol=1e-6)

    def target(accessor: int) -> int | None:
        return gltf.bufferViews[gltf.accessors[accessor].bufferView].target

    attributes = [a for a in vars(primitives[0].attributes).values() if a is not None]
    assert {target(a) for a in attributes} == {pygltflib.ARRAY_BUFFER}
    assert target(primitives[0].indices) == pygltflib.ELEMENT_ARRAY_BUFFER
    assert target(skin.inverseBindMatrices) is None
    assert all(view.byteOffset % 4 == 0 for view in gltf.bufferViews)


def test_influences_are_top_k_summing_to_one_in_float32():
    weights = np.random.default_rng(1).random((20000, 30)) ** 4
    weights[0] = np.eye(30)[7]
    joints, stored = influences(weights, 5)
    assert joints.shape == stored.shape == (20000, 8) and stored.dtype == np.float32
    np.testing.assert_array_equal(joints[0], [7, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(stored[0], [1, 0, 0, 0, 0, 0, 0, 0])
    index, top = top_k_weights(weights, 5)
    np.testing.assert_array_equal(joints[1:, :5], index[1:])
    np.testing.assert_allclose(stored[:, :5], top, atol=1e-7)
    # Within half a float32 ulp below 1, which plain rounding of each weight does not reach.
    assert np.abs(stored.sum(axis=1, dtype=np.float64) - 1.0).max() <= 2**-25
    with pytest.raises(ValueError):
        influences(weights, 0)


def test_materials_uvs_and_colors(tmp_path):
    rig = chain_rig(3)
    tube, ball = rig.mesh.parts
    rng = np.random.default_rng(0)
    texture = Image.fromarray(rng.integers(0, 256, (16, 8, 3), dtype=np.uint8))
    normal_map = Image.fromarray(rng.integers(0, 256, (4, 4, 4), dtype=np.uint8))
    uv = rng.random((len(tube.vertices), 2))
    material = PBRMaterial(
        baseColorTexture=texture,
        normalTexture=normal_map,
        baseColorFactor=[255, 128, 0, 255],
        metallicFactor=0.25,
        roughnessFactor=0.75,
        alphaMode="MASK",
        alphaCutoff=0.3,
        doubleSided=True,
    )
    tube.visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    colors = rng.integers(0, 256, (len(ball.vertices), 4), dtype=np.uint8)
    ball.visual = trimesh.visual.ColorVisuals(ball, vertex_colors=colors)
    path = tmp_path / "visuals.glb"
    write_glb(path, rig)

    gltf = pygltflib.GLTF2.load(path)
    tube_primitive, ball_primitive = gltf.meshes[0].primitives
    # glTF's V runs down the image, trimesh's up.
    stored_uv = read_accessor(gltf, tube_primitive.attributes.TEXCOORD_0)
    np.testing.assert_allclose(stored_uv, np.column_stack([uv[:, 0], 1 - uv[:, 1]]), atol=1e-6)
    written = gltf.materials[tube_primitive.material]
    assert written.alphaMode == "MASK" and written.alphaCutoff == 0.3 and written.doubleSided
    pbr = written.pbrMetallicRoughness
    assert (pbr.metallicFactor, pbr.roughnessFactor) == (0.25, 0.75)
    np.testing.assert_allclose(pbr.baseColorFactor, [1.0, 128 / 255, 0.0, 1.0])
    assert ball_primitive.material is None
    np.testing.assert_array_equal(read_accessor(gltf, ball_primitive.attributes.COLOR_0), colors)
    assert gltf.accessors[ball_primitive.attributes.COLOR_0].normalized

    # trimesh reads back the same UVs, texture pixels and normal map as it was given.
    loaded = trimesh.load(path, force="scene").dump()
    textured = next(part for part in loaded if len(part.vertices) == len(tube.vertices))
    np.testing.assert_allclose(textured.visual.uv, uv, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(textured.visual.material.baseColorTexture), np.asarray(texture))
    np.testing.assert_array_equal(np.asarray(textured.visual.material.normalTexture), np.asarray(normal_map))


def test_simple_material_is_dielectric(tmp_path):
    rig = chain_rig(3)
    part = rig.mesh.parts[0]
    material = SimpleMaterial(diffuse=[51, 102, 204, 255])
    part.visual = trimesh.visual.TextureVisuals(uv=np.zeros((len(part.vertices), 2)), material=material)
    path = tmp_path / "simple.glb"
    write_glb(path, rig)
    pbr = pygltflib.GLTF2.load(path).materials[0].pbrMetallicRoughness
    assert pbr.metallicFactor == 0.0
    np.testing.assert_allclose(pbr.baseColorFactor, [0.2, 0.4, 0.8, 1.0])


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    path = tmp_path / "out.glb"
    path.write_bytes(b"previous")

    def fail(self):
        raise RuntimeError("disk full")

    monkeypatch.setattr(pygltflib.GLTF2, "save_to_bytes", fail)
    with pytest.raises(RuntimeError):
        write_glb(path, chain_rig(3))
    assert path.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["out.glb"]


def obj_rig(name: str) -> Rig:
    obj = trimesh.load(RIGGED / f"{name}.obj", process=False)
    skeleton, weights = read_rignet(RIGGED / f"{name}_rig.txt", len(obj.vertices))
    return Rig(Mesh.from_arrays(obj.vertices, obj.faces, name), skeleton, weights)


def cesium_man() -> Rig:
    """CesiumMan's textured original as loaded (saved pose = the OBJ's), weighted as the nearest OBJ vertex."""
    rig = obj_rig("khronos_CesiumMan")
    mesh = load_mesh(RIGGED / "khronos_CesiumMan.glb")
    distance, nearest = cKDTree(rig.mesh.vertices).query(mesh.vertices)
    assert distance.max() < 1e-5
    return Rig(mesh, rig.skeleton, rig.weights[nearest])


@requires_shared
def test_textured_original_keeps_its_texture(tmp_path):
    rig = cesium_man()
    path = tmp_path / "cesium.glb"
    write_glb(path, rig)
    (original,) = rig.mesh.parts
    (written,) = trimesh.load(path, force="scene").dump()
    np.testing.assert_allclose(written.visual.uv, original.visual.uv, atol=1e-6)
    pixels = [np.asarray(part.visual.material.baseColorTexture) for part in (written, original)]
    np.testing.assert_array_equal(*pixels)


@requires_shared
@requires_rigcheck
@pytest.mark.parametrize(
    "name, file, max_influences, demo_animation",
    [
        ("quaternius_Avocado", "avocado.glb", 8, False),  # 10 influences in the source: truncated, two sets
        ("khronos_RiggedSimple", "simple.gltf", 4, False),
        ("cesium", "cesium.glb", 4, False),  # textured
        ("cesium", "cesium_demo.glb", 4, True),
        ("quaternius_Spider", "spider_demo.gltf", 4, True),
    ],
)
@pytest.mark.slow
def test_rigcheck_accepts(tmp_path, name, file, max_influences, demo_animation):
    rig = cesium_man() if name == "cesium" else obj_rig(name)
    path = tmp_path / file
    write_glb(path, rig, max_influences, demo_animation)
    report = assert_rigcheck_passes(path, tmp_path)
    assert "errors=0 warnings=0" in report


def signed_angles(quaternions: np.ndarray) -> np.ndarray:
    """`(K,J)` each joint's rotation angle over the keyframes, signed along its largest rotation's axis."""
    vectors = Rotation.from_quat(quaternions.reshape(-1, 4)).as_rotvec().reshape(quaternions.shape[:2] + (3,))
    largest = np.take_along_axis(vectors, np.linalg.norm(vectors, axis=2).argmax(axis=0)[None, :, None], axis=0)[0]
    axes = largest / np.linalg.norm(largest, axis=1, keepdims=True).clip(min=1e-12)
    return np.einsum("kja,ja->kj", vectors, axes)


def test_demo_clip_bends_every_joint_in_a_wave_down_each_chain():
    skeleton = read_rignet(MANNEQUIN_RIG)[0]
    times, quaternions = demo_clip(skeleton.joints, skeleton.parents)
    assert 1.0 <= times[-1] - times[0] <= 5.0 and np.all(np.diff(times) > 0)
    assert quaternions.shape == (len(times), len(skeleton), 4)
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(quaternions[0], quaternions[-1], atol=1e-12)  # loops without a seam
    root = skeleton.root
    np.testing.assert_allclose(np.abs(quaternions[:, root, 3]), 1.0)

    angles = signed_angles(quaternions)
    moving = np.flatnonzero(skeleton.parents >= 0)
    swing = np.degrees(np.abs(angles[:, moving]).max(axis=0))
    assert np.all((swing > 15) & (swing <= 30)), swing  # visible, yet modest
    vectors = Rotation.from_quat(quaternions[:, moving].reshape(-1, 4)).as_rotvec().reshape(len(times), -1, 3)
    bones = skeleton.joints[moving] - skeleton.joints[skeleton.parents[moving]]
    along = np.abs(np.einsum("kja,ja->kj", vectors, bones / np.linalg.norm(bones, axis=1, keepdims=True)))
    assert along.max() < 1e-12  # a bend, never a twist about the bone

    # Each joint swings as its parent did a fixed few keyframes before (either way about its own
    # axis): the wave travels down the chains.
    cycle = angles[:-1]

    def follows(joint: int, shift: int) -> bool:
        earlier = np.roll(cycle[:, skeleton.parents[joint]], shift)
        return np.allclose(earlier, cycle[:, joint]) or np.allclose(earlier, -cycle[:, joint])

    lags = {next(s for s in range(1, len(cycle)) if follows(j, s)) for j in moving if skeleton.parents[j] != root}
    assert len(lags) == 1 and 0 < lags.pop() < len(cycle) / 2


def node_world_matrices(gltf: pygltflib.GLTF2, rotations: dict[int, np.ndarray]) -> np.ndarray:
    """Every node's world matrix `(N,4,4)` with `rotations` (node -> quaternion) in place of its own."""
    world = np.tile(np.eye(4), (len(gltf.nodes), 1, 1))
    stack = [(node, np.eye(4)) for node in gltf.scenes[gltf.scene].nodes]
    while stack:
        index, parent = stack.pop()
        node = gltf.nodes[index]
        local = np.eye(4)
        local[:3, 3] = node.translation or [0.0, 0.0, 0.0]
        if index in rotations:
            local[:3, :3] = Rotation.from_quat(rotations[index]).as_matrix()
        world[index] = parent @ local
        stack += [(child, world[index]) for child in node.children]
    return world


def test_demo_animation_in_the_file_moves_the_mesh_as_the_clip_says(tmp_path):
    rig = chain_rig(6)
    path = tmp_path / "chain.gltf"
    write_glb(path, rig, 4, demo_animation=True)
    gltf = pygltflib.GLTF2.load(path)
    (animation,) = gltf.animations
    skin = gltf.skins[0]
    moving = [skin.joints[j] for j in np.flatnonzero(rig.skeleton.parents >= 0)]
    assert sorted(c.target.node for c in animation.channels) == sorted(moving)
    assert {c.target.path for c in animation.channels} == {"rotation"}

    # As a viewer plays it: the samplers' rotations on the joint nodes, skinned with the file's own data.
    primitive = gltf.meshes[0].primitives[0]  # the tube
    positions = read_accessor(gltf, primitive.attributes.POSITION).astype(np.float64)
    joints = read_accessor(gltf, primitive.attributes.JOINTS_0)
    weights = read_accessor(gltf, primitive.attributes.WEIGHTS_0).astype(np.float64)
    inverse_binds = read_accessor(gltf, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    keyframes = read_accessor(gltf, animation.samplers[0].input)[:, 0]
    np.testing.assert_allclose(keyframes, demo_clip(rig.skeleton.joints, rig.skeleton.parents)[0], atol=1e-6)
    diagonal = np.linalg.norm(np.ptp(rig.mesh.vertices, axis=0))
    moved = []
    for k in range(len(keyframes)):
        rotations = {
            c.target.node: read_accessor(gltf, animation.samplers[c.sampler].output)[k] for c in animation.channels
        }
        skinning = node_world_matrices(gltf, rotations)[skin.joints] @ inverse_binds
        blended = np.einsum("vi,viab->vab", weights, skinning[joints])
        posed = np.einsum("vab,vb->va", blended[:, :3, :3], positions) + blended[:, :3, 3]
        moved.append(np.linalg.norm(posed - positions, axis=1) / diagonal)

        # The same pose through rigcli's own skinning of the clip's rotations: the right nodes turned.
        clip = Rotation.from_quat(demo_clip(rig.skeleton.joints, rig.skeleton.parents)[1][k]).as_matrix()
        span = rig.mesh.part_slices()[0]
        stored = read_weights(joints, weights, len(rig.skeleton))
        expected = linear_blend_skinning(rig.mesh.vertices[span], stored, pose_transforms(rig.skeleton, clip))
        np.testing.assert_allclose(posed, expected, atol=1e-5 * diagonal)
    moved = np.array(moved)
    assert moved.max() > 0.1 and np.median(moved.max(axis=0)) > 0.02  # the whole tube bends, visibly
    # Every joint's own vertices move at some keyframe but the root's (it stays, so its vertices do too).
    dominant = weights.argmax(axis=1)
    owner = joints[np.arange(len(joints)), dominant]
    for joint in np.unique(owner):
        if joint != rig.skeleton.root and rig.skeleton.parents[joint] != rig.skeleton.root:
            assert moved[:, owner == joint].max() > 0.01, joint


def read_weights(joints: np.ndarray, weights: np.ndarray, joint_count: int) -> np.ndarray:
    """`(V,J)` dense weights from JOINTS_0/WEIGHTS_0."""
    dense = np.zeros((len(joints), joint_count))
    np.add.at(dense, (np.repeat(np.arange(len(joints)), joints.shape[1]), joints.ravel()), weights.ravel())
    return dense
