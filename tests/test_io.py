"""Mesh input (every format, scenes, rigged inputs, bad files) and the Articulation-XL NPZ layout."""

import hashlib
import logging

import numpy as np
import PIL.Image
import pytest
import scipy.sparse
import trimesh
from scipy.spatial import cKDTree

from conftest import RIGGED, requires_shared
from rigcli.errors import InputError
from rigcli.io import Sample, load_mesh, read_articulation_npz, read_rignet, write_articulation_npz
from rigcli.rig import Mesh, Rig, Skeleton


def solid() -> trimesh.Trimesh:
    """A non-symmetric closed mesh, so a wrong transform or vertex order shows."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.vertices *= [1.0, 2.0, 0.5]
    mesh.vertices += [0.3, -0.2, 1.0]
    return mesh


def farthest_miss(points: np.ndarray, reference: np.ndarray) -> float:
    """Largest distance from a reference point to the nearest of `points`, relative to the bbox diagonal."""
    return float(cKDTree(points).query(reference)[0].max() / np.linalg.norm(np.ptp(reference, axis=0)))


@pytest.mark.parametrize("extension", ["obj", "ply", "off", "glb", "stl"])
def test_format_round_trip_keeps_geometry(tmp_path, extension):
    original = solid()
    path = tmp_path / f"model.{extension}"
    original.export(path)
    mesh = load_mesh(path)
    corners = mesh.vertices[mesh.faces]
    assert np.allclose(corners, original.vertices[original.faces], atol=1e-5)
    if extension != "stl":  # STL stores loose triangles, so only faces keep their order
        assert np.allclose(mesh.vertices, original.vertices, atol=1e-5)
    assert mesh.name == "model"


def test_scene_parts_are_placed_by_their_node_transforms(tmp_path):
    first, second = solid(), trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    place_first = trimesh.transformations.translation_matrix([5.0, 0.0, 0.0])
    place_second = trimesh.transformations.rotation_matrix(0.7, [0, 1, 1]) * 2.0
    place_second[3, 3] = 1.0
    scene = trimesh.Scene()
    scene.add_geometry(first, node_name="a", transform=place_first)
    scene.add_geometry(second, node_name="b", transform=place_second)
    path = tmp_path / "scene.glb"
    scene.export(path)

    mesh = load_mesh(path)
    assert len(mesh.parts) == 2
    expected = {len(first.vertices): first.copy().apply_transform(place_first),
                len(second.vertices): second.copy().apply_transform(place_second)}
    for part, vertices in zip(mesh.parts, mesh.part_slices()):
        assert np.allclose(mesh.vertices[vertices], expected[len(part.vertices)].vertices, atol=1e-5)
    assert len(mesh.faces) == len(first.faces) + len(second.faces)


def sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write(path, content: str):
    path.write_text(content)
    return path


TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
BAD_INPUTS = {
    "missing file": lambda d: d / "absent.obj",
    "a folder": lambda d: (d / "folder.obj").mkdir() or d / "folder.obj",
    "text named .obj": lambda d: write(d / "notes.obj", "these are my notes\nnot a mesh\n"),
    "corrupt glb": lambda d: write(d / "broken.glb", "glTF garbage"),
    "corrupt fbx": lambda d: write(d / "broken.fbx", "Kaydara FBX Binary garbage"),
    "unsupported extension": lambda d: write(d / "model.xyz", TRIANGLE),
    "no vertices": lambda d: write(d / "empty.obj", ""),
    "point cloud": lambda d: write(d / "points.obj", TRIANGLE + "v 0 0 1\n"),
    "nan vertex": lambda d: write(d / "nan.obj", TRIANGLE + "v 0 0 nan\nf 1 2 3\nf 1 2 4\n"),
    "missing vertex": lambda d: write(d / "index.obj", TRIANGLE + "v 0 0 1\nf 1 2 3\nf 1 2 9\n"),
    "zero area faces": lambda d: write(d / "zero.obj", "v 0 0 0\nv 1 1 1\nv 2 2 2\nv 0 0 1\nf 1 2 3\nf 1 1 4\n"),
    "single flat triangle": lambda d: write(d / "flat.obj", TRIANGLE + "f 1 2 3\n"),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_one_input_error_naming_the_file(tmp_path, case):
    path = BAD_INPUTS[case](tmp_path)
    with pytest.raises(InputError, match=path.name):
        load_mesh(path)


def test_flat_plane_and_point_cloud_say_why(tmp_path):
    plane = trimesh.creation.box(extents=[2.0, 2.0, 1e-6])
    plane.export(tmp_path / "plane.ply")
    with pytest.raises(InputError, match="flat"):
        load_mesh(tmp_path / "plane.ply")
    trimesh.PointCloud(np.random.default_rng(0).random((50, 3))).export(tmp_path / "cloud.ply")
    with pytest.raises(InputError, match="point cloud"):
        load_mesh(tmp_path / "cloud.ply")
    with pytest.raises(InputError, match=r"\.obj, \.ply"):
        load_mesh(write(tmp_path / "model.dae", TRIANGLE))


def test_too_many_faces_is_rejected(tmp_path, monkeypatch):
    monkeypatch.setattr("rigcli.io.mesh.MAX_FACES", 10)
    solid().export(tmp_path / "big.ply")
    with pytest.raises(InputError, match="more than the 10"):
        load_mesh(tmp_path / "big.ply")


@requires_shared
def test_textured_original_keeps_uvs_and_texture():
    mesh = load_mesh(RIGGED / "khronos_CesiumMan.glb")
    (part,) = mesh.parts
    assert part.visual.uv.shape == (len(part.vertices), 2)
    assert isinstance(part.visual.material.baseColorTexture, PIL.Image.Image)
    assert part.visual.material.baseColorTexture.size[0] > 1


@requires_shared
def test_missing_texture_image_is_a_warning(caplog):
    with caplog.at_level(logging.WARNING, logger="rigcli"):
        load_mesh(RIGGED / "godot_LeftHandHumanoid.gltf")
    assert "hand.png is missing" in caplog.text


@requires_shared
@pytest.mark.parametrize("name", ["khronos_CesiumMan", "khronos_RiggedFigure"])
def test_skinned_gltf_in_saved_pose_matches_its_obj(name, caplog):
    with caplog.at_level(logging.WARNING, logger="rigcli"):
        mesh = load_mesh(RIGGED / f"{name}.glb")
    assert "dropped" in caplog.text
    obj = trimesh.load(RIGGED / f"{name}.obj", process=False)
    assert farthest_miss(mesh.vertices, obj.vertices) < 1e-5
    assert farthest_miss(obj.vertices, mesh.vertices) < 1e-5


@requires_shared
def test_fox_saved_pose_differs_from_its_bind_pose():
    obj = trimesh.load(RIGGED / "khronos_Fox.obj", process=False)
    assert farthest_miss(load_mesh(RIGGED / "khronos_Fox.glb").vertices, obj.vertices) > 1e-3
    assert farthest_miss(load_mesh(RIGGED / "khronos_Fox.glb", bind_pose=True).vertices, obj.vertices) < 1e-5


@requires_shared
def test_fbx_is_read_y_up_in_metres_like_its_obj():
    """The OBJ is Blender's Z-up world written as (x, z, -y), in metres; the FBX stores centimetres."""
    path = RIGGED / "quaternius_Female_Casual.fbx"
    obj = trimesh.load(RIGGED / "quaternius_Female_Casual.obj", process=False)
    before = sha256(path)
    bind = load_mesh(path, bind_pose=True)
    saved = load_mesh(path)
    assert sha256(path) == before
    assert farthest_miss(bind.vertices, obj.vertices) < 1e-5
    assert farthest_miss(obj.vertices, bind.vertices) < 1e-5
    assert len(bind.parts) > 1  # one part per material
    assert all(part.visual.material.metallicFactor == 0 for part in bind.parts)  # not glTF's default metal
    # saved with the arms lowered: same surface, same height, narrower
    assert saved.vertices.shape == bind.vertices.shape
    assert np.ptp(saved.vertices[:, 1]) == pytest.approx(np.ptp(bind.vertices[:, 1]), rel=0.05)
    assert np.ptp(saved.vertices[:, 0]) < 0.5 * np.ptp(bind.vertices[:, 0])


@requires_shared
def test_loading_leaves_the_input_unchanged():
    for name in ["khronos_Fox.glb", "godot_LeftHandHumanoid.gltf", "khronos_Fox.obj"]:
        before = sha256(RIGGED / name)
        load_mesh(RIGGED / name)
        assert sha256(RIGGED / name) == before


def synthetic_rig() -> Rig:
    mesh = Mesh.from_arrays(solid().vertices, solid().faces)
    skeleton = Skeleton(np.array([[0.3, -1.0, 1.0], [0.3, 0.0, 1.0], [0.3, 1.0, 1.0]]), np.array([-1, 0, 1]), ["hip", "spine", "head"])
    height = mesh.vertices[:, 1]
    weights = np.stack([(height < -0.5), (abs(height) <= 0.5), (height > 0.5)], axis=1).astype(float)
    weights[:, 1] += 0.25
    return Rig(mesh, skeleton, scipy.sparse.csr_matrix(weights / weights.sum(axis=1, keepdims=True)))


def assert_same_rig(read: Rig, written: Rig) -> None:
    assert np.allclose(read.mesh.vertices, written.mesh.vertices)
    assert np.array_equal(read.mesh.faces, written.mesh.faces)
    assert np.allclose(read.skeleton.joints, written.skeleton.joints)
    assert np.array_equal(read.skeleton.parents, written.skeleton.parents)
    assert read.skeleton.names == written.skeleton.names
    assert np.allclose(read.dense_weights(), written.dense_weights())


def test_npz_round_trip_of_a_synthetic_rig(tmp_path):
    rig = synthetic_rig()
    points = np.random.default_rng(1).random((64, 6))
    write_articulation_npz(tmp_path / "shard.npz", [Sample(rig, points, "a"), Sample(rig, None, "b")])
    first, second = read_articulation_npz(tmp_path / "shard.npz")
    assert (first.uuid, second.uuid) == ("a", "b")
    assert_same_rig(first.rig, rig)
    assert np.allclose(first.points, points, atol=1e-3)  # stored as float16, as released
    assert second.points is None
    records = np.load(tmp_path / "shard.npz", allow_pickle=True)["arr_0"]
    assert {"vertices", "faces", "normals", "joints", "bones", "root_index", "uuid", "pc_w_norm", "joint_names",
            "skinning_weights_value", "skinning_weights_row", "skinning_weights_col",
            "skinning_weights_shape"} == set(records[0])


def test_npz_reads_the_save_script_spelling_and_names_a_bad_sample(tmp_path):
    rig = synthetic_rig()
    weights = scipy.sparse.coo_matrix(rig.weights)
    record = {"vertices": rig.mesh.vertices, "faces": rig.mesh.faces, "joints": rig.skeleton.joints,
              "bones": np.array([[0, 1], [1, 2]]), "root_index": 0, "uuid": "plural", "joint_names": ["a", "b", "c"],
              "skinning_weights_value": weights.data, "skinning_weights_rows": weights.row,
              "skinning_weights_cols": weights.col, "skinning_weights_shape": weights.shape}
    broken = dict(record, uuid="cyclic", bones=np.array([[0, 1], [1, 0]]))
    np.savez_compressed(tmp_path / "plural.npz", [record])
    (sample,) = read_articulation_npz(tmp_path / "plural.npz")
    assert np.allclose(sample.rig.dense_weights(), rig.dense_weights())
    np.savez_compressed(tmp_path / "broken.npz", [record, broken])
    with pytest.raises(InputError, match="cyclic"):
        read_articulation_npz(tmp_path / "broken.npz")


@requires_shared
def test_npz_round_trip_of_an_artist_rig(tmp_path):
    mesh = load_mesh(RIGGED / "khronos_RiggedSimple.obj")
    skeleton, weights = read_rignet(RIGGED / "khronos_RiggedSimple_rig.txt", len(mesh.vertices))
    rig = Rig(mesh, skeleton, weights)
    write_articulation_npz(tmp_path / "artist.npz", [Sample(rig, None, "RiggedSimple")])
    (sample,) = read_articulation_npz(tmp_path / "artist.npz")
    assert_same_rig(sample.rig, rig)
