"""Awkward inputs a new user tries (issue 31): each of these once misbehaved, and must not again."""

from __future__ import annotations

import errno
import hashlib
import io
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh
from PIL import Image

import rigcli.export.formats
from conftest import RIGGED, requires_shared
from rigcli.batch import SKIPPED, plan, triage
from rigcli.cli.common import run
from rigcli.cli.rig import command as rig_command
from rigcli.errors import InputError, RigcliError
from rigcli.export.formats import write_rig
from rigcli.io.atomic import atomic_output
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet, write_rignet
from rigcli.pipeline import check_overlap
from rigcli.rig import Mesh, Rig, Skeleton

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MANNEQUIN = EXAMPLES / "mannequin.obj"
MANNEQUIN_RIG = EXAMPLES / "mannequin_rig.txt"


def run_module(module: str, *args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def two_joint_rig(mesh: Mesh) -> Rig:
    """A rig with no model behind it: a bone along the mesh's box diagonal, every vertex on its root."""
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    skeleton = Skeleton(np.array([low, high]), np.array([-1, 0]), ("root", "tip"))
    weights = np.zeros((len(mesh.vertices), 2))
    weights[:, 0] = 1.0
    return Rig(mesh, skeleton, weights)


# 1. An output that is the input.


def test_output_equal_to_the_input_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    model = tmp_path / "model.glb"
    trimesh.load(MANNEQUIN, process=False).export(model)
    os.link(model, tmp_path / "hard.glb")
    (tmp_path / "soft.glb").symlink_to(model)
    before = digest(model)
    for output in (model, tmp_path / "hard.glb", tmp_path / "soft.glb", tmp_path / "." / "model.glb"):
        with pytest.raises(SystemExit) as exit:
            run(rig_command, [str(model), "--skeleton", str(MANNEQUIN_RIG), "-o", str(output)])
        error = capsys.readouterr().err
        assert exit.value.code == 1 and "destroy the input" in error and len(error.strip().splitlines()) == 1
    assert digest(model) == before


def test_batch_output_equal_to_an_input_is_refused(tmp_path: Path) -> None:
    # Skeletons given from the output folder: a.obj's a_rig.txt output is its own skeleton.
    (tmp_path / "in").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "in" / "a.obj").write_bytes(MANNEQUIN.read_bytes())
    skeleton = tmp_path / "out" / "a_rig.txt"
    skeleton.write_bytes(MANNEQUIN_RIG.read_bytes())
    report = tmp_path / "report.json"
    result = run_module("rigcli.cli.batch", tmp_path / "in", "-o", tmp_path / "out", "--skeletons",
                        tmp_path / "out", "--format", "rignet", "--report", report)
    assert result.returncode == 1, result.stderr
    entry = json.loads(report.read_text())["files"][0]
    assert entry["status"] == "failed" and "overwrite the input" in entry["error"]
    assert skeleton.read_bytes() == MANNEQUIN_RIG.read_bytes()


# 2. Small models in _rig.txt.


def test_rig_text_round_trips_a_micrometre_model_exactly(tmp_path: Path) -> None:
    truth = read_rignet(MANNEQUIN_RIG)[0]
    tiny = Skeleton(truth.joints * 1e-6, truth.parents, truth.names)
    write_rignet(tmp_path / "tiny_rig.txt", tiny)
    assert np.array_equal(read_rignet(tmp_path / "tiny_rig.txt")[0].joints, tiny.joints)


def test_skeleton_with_coincident_joints_is_refused(tmp_path: Path) -> None:
    truth = read_rignet(MANNEQUIN_RIG)[0]
    lines = [f"joints {n} {x * 1e-6:.6f} {y * 1e-6:.6f} {z * 1e-6:.6f}" for n, (x, y, z) in zip(truth.names, truth.joints)]
    lines.append(f"root {truth.names[truth.root]}")
    lines += [f"hier {truth.names[p]} {truth.names[c]}" for p, c in truth.bones]
    rounded = tmp_path / "rounded_rig.txt"
    rounded.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="zero length"):
        read_rignet(rounded)


# 3. A failed run leaves none of its outputs.


def test_a_failed_output_takes_the_written_ones_with_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def full_disk(path: Path, *args: object) -> None:
        with atomic_output(path) as temporary:
            temporary.write_bytes(b"half a file")
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(rigcli.export.formats, "write_glb", full_disk)
    arguments = [str(MANNEQUIN), "--skeleton", str(MANNEQUIN_RIG),
                 "--skeleton-only", str(tmp_path / "s_rig.txt"), "-o", str(tmp_path / "a_rig.txt"),
                 "-o", str(tmp_path / "a.glb")]
    with pytest.raises(RigcliError, match="No space left"):
        rig_command.main(arguments, standalone_mode=False)
    assert not list(tmp_path.iterdir())



def test_rig_says_it_wrote_its_outputs_only_once_they_are_there(tmp_path: Path) -> None:
    outputs = (tmp_path / "s_rig.txt", tmp_path / "a.glb")
    present = []

    class Watch(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if record.getMessage().startswith("wrote"):
                present.append([path.is_file() for path in outputs])

    logger, watch = logging.getLogger("rigcli"), Watch()
    level = logger.level
    logger.addHandler(watch)
    logger.setLevel(logging.INFO)
    try:
        rig_command.main([str(MANNEQUIN), "--skeleton", str(MANNEQUIN_RIG), "--skeleton-only", str(outputs[0]),
                          "-o", str(outputs[1])], standalone_mode=False)
    finally:
        logger.removeHandler(watch)
        logger.setLevel(level)
    assert present == [[True, True], [True, True]]


# 4. OBJ faces numbered from 0.


def test_obj_face_index_zero_is_refused(tmp_path: Path) -> None:
    obj = tmp_path / "zero.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 0 1 2\nf 0 2 3\nf 0 1 3\nf 1 2 3\n")
    with pytest.raises(InputError, match=r"zero.obj:5: face index 0; OBJ indices start at 1"):
        load_mesh(obj)
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nf 1/1 2/1 3/1\nf 1/1 2/0 4/1\n")
    with pytest.raises(InputError, match="index 0"):
        load_mesh(obj)
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -3 -2\nf 1 2 4\nf 10 2 3\n")
    with pytest.raises(InputError) as raised:  # 10 is out of range, but not a 0
        load_mesh(obj)
    assert "index 0" not in str(raised.value)


# 5. NaN coordinates.


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_nan_input_is_one_line_without_library_warnings(tmp_path: Path, value: str) -> None:
    bad = tmp_path / f"{value}.obj"
    bad.write_text(f"v 0 0 0\nv 1 0 0\nv {value} 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 2 4\nf 2 3 4\n")
    result = run_module("rigcli.cli.rig", bad, "--skeleton", MANNEQUIN_RIG, "-o", tmp_path / "o.glb")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [f"rig: error: input {bad} has vertex coordinates that are NaN or infinite"]


# 6. Skeleton files.


def test_skeleton_with_a_byte_order_mark_is_read(tmp_path: Path) -> None:
    marked = tmp_path / "bom_rig.txt"
    marked.write_bytes(b"\xef\xbb\xbf" + MANNEQUIN_RIG.read_bytes())
    assert read_rignet(marked)[0].names == read_rignet(MANNEQUIN_RIG)[0].names


def test_joint_name_with_a_space_says_why(tmp_path: Path) -> None:
    spaced = tmp_path / "space_rig.txt"
    spaced.write_text("joints left hip 0 0 0\njoints knee 0 1 0\nroot knee\n")
    with pytest.raises(InputError, match="space_rig.txt:1: .*names cannot contain spaces"):
        read_rignet(spaced)


def test_a_few_joints_far_outside_the_mesh_are_named_in_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    mesh = load_mesh(MANNEQUIN)
    truth = read_rignet(MANNEQUIN_RIG)[0]
    joints = truth.joints.copy()
    joints[truth.names.index("left_wrist")] += [0.0, 0.0, 10.0]
    with caplog.at_level(logging.WARNING, logger="rigcli"):
        check_overlap(mesh, Skeleton(joints, truth.parents, truth.names))
    assert "1 of 22 joints lie far outside the mesh: left_wrist" in caplog.text


# 7. --skip-existing trusts only whole outputs.


def test_skip_existing_redoes_truncated_and_foreign_outputs(tmp_path: Path) -> None:
    inputs, outputs = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    outputs.mkdir()
    for name in ("a", "b", "c"):
        (inputs / f"{name}.obj").write_bytes(MANNEQUIN.read_bytes())
    rig = two_joint_rig(load_mesh(MANNEQUIN))
    for name in ("a", "c"):
        write_rig(outputs / f"{name}.glb", rig)
        write_rig(outputs / f"{name}_rig.txt", rig)
    whole = (outputs / "a.glb").read_bytes()
    (outputs / "a.glb").write_bytes(whole[: len(whole) // 2])
    (outputs / "b.glb").write_bytes(b"<html>not a model</html>")
    (outputs / "b_rig.txt").write_text("joints a 0 0 0\n")
    todo, settled = triage(plan(inputs, outputs, [".glb", "_rig.txt"]), skip_existing=True)
    assert [(r.source.name, r.status) for r in settled] == [("c.obj", SKIPPED)]
    assert {task.source.name: [path.name for path in task.stale] for task in todo} == {
        "a.obj": ["a.glb"], "b.obj": ["b.glb", "b_rig.txt"]
    }


# 8. FBX that is not FBX.


def test_fbx_garbage_is_unreadable_or_corrupt(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.fbx"
    garbage.write_bytes(b"this is no FBX file\n" * 50)
    with pytest.raises(InputError, match=r"garbage.fbx: the file is unreadable or corrupt FBX \(Not an FBX file\)"):
        load_mesh(garbage)


# 9. Textures keep their bytes and are written once.


def glb_images(path: Path) -> list[tuple[str, bytes]]:
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()
    views = [gltf.bufferViews[image.bufferView] for image in gltf.images]
    return [(image.mimeType, blob[v.byteOffset: v.byteOffset + v.byteLength]) for image, v in zip(gltf.images, views)]


def fbx_images(path: Path) -> list[bytes]:
    """The embedded image files of an FBX, as its reader hands them to the materials."""
    mesh = load_mesh(path)
    found = {image.info["rigcli.file"] for part in mesh.parts for image in [part.visual.material.baseColorTexture]}
    return sorted(found)


@requires_shared
def test_cesium_man_keeps_its_one_jpeg(tmp_path: Path) -> None:
    source = RIGGED / "khronos_CesiumMan.glb"
    (original,) = glb_images(source)
    rig = two_joint_rig(load_mesh(source))
    write_rig(tmp_path / "man.glb", rig)
    write_rig(tmp_path / "man.fbx", rig)
    assert glb_images(tmp_path / "man.glb") == [original]
    assert fbx_images(tmp_path / "man.fbx") == [original[1]]
    assert (tmp_path / "man.fbx").read_bytes().count(original[1]) == 1


def jpeg(color: tuple[int, int, int]) -> bytes:
    stream = io.BytesIO()
    Image.new("RGB", (64, 64), color).save(stream, format="JPEG", quality=90)
    return stream.getvalue()


def test_two_materials_share_their_images_and_keep_their_bytes(tmp_path: Path) -> None:
    # Three boxes: two share a material with a red JPEG, the third has a blue one.
    images = [jpeg((200, 20, 20)), jpeg((20, 20, 200))]
    materials = [trimesh.visual.material.PBRMaterial(name=f"m{i}", baseColorTexture=Image.open(io.BytesIO(data)))
                 for i, data in enumerate(images)]
    scene = trimesh.Scene()
    for index, material in enumerate([materials[0], materials[0], materials[1]]):
        box = trimesh.creation.box(extents=(1.0, 2.0, 0.5 + index))
        box.apply_translation((1.5 * index, 0.0, 0.0))
        box.visual = trimesh.visual.TextureVisuals(uv=np.random.default_rng(index).random((len(box.vertices), 2)),
                                                   material=material)
        scene.add_geometry(box, geom_name=f"box{index}")
    model = tmp_path / "boxes.glb"
    scene.export(model)
    originals = sorted(data for _, data in glb_images(model))
    rig = two_joint_rig(load_mesh(model))
    write_rig(tmp_path / "rigged.glb", rig)
    write_rig(tmp_path / "rigged.fbx", rig)
    written = glb_images(tmp_path / "rigged.glb")
    assert sorted(data for _, data in written) == originals
    assert {mime for mime, _ in written} == {"image/jpeg"}
    assert fbx_images(tmp_path / "rigged.fbx") == originals
    assert [(tmp_path / "rigged.fbx").read_bytes().count(data) for data in originals] == [1, 1]  # each once
