"""Every development model rigged with its own skeleton opens, binds and poses in real consumers."""

from __future__ import annotations

from pathlib import Path

import pygltflib
import pytest

from conftest import RIGGED, assert_rigcheck_passes, rigged_models, requires_rigcheck, requires_shared
from rigcli.export.glb import write_glb
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.pipeline import rig_mesh

pytestmark = [requires_shared, requires_rigcheck]

# godot_LeftHandHumanoid.gltf names a texture, hand.png, that is not shipped beside it.
TEXTURED_ORIGINALS = ["khronos_CesiumMan.glb", "khronos_Fox.glb", "godot_platformer_player.glb"]


@pytest.mark.parametrize("name", rigged_models())
def test_rigged_with_own_skeleton_passes_rigcheck(tmp_path: Path, name: str) -> None:
    mesh = load_mesh(RIGGED / f"{name}.obj")
    skeleton, _ = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    output = tmp_path / f"{name}.glb"
    write_glb(output, rig_mesh(mesh, skeleton))
    report = assert_rigcheck_passes(output, tmp_path / "report")
    assert report.count("PASS") == 3, report


def textured_materials(gltf: pygltflib.GLTF2) -> int:
    return sum(1 for m in gltf.materials if m.pbrMetallicRoughness and m.pbrMetallicRoughness.baseColorTexture)


@pytest.mark.parametrize("original", TEXTURED_ORIGINALS)
def test_textured_original_keeps_its_textures(tmp_path: Path, original: str) -> None:
    source = RIGGED / original
    name = source.stem
    mesh = load_mesh(source)
    skeleton, _ = read_rignet(RIGGED / f"{name}_rig.txt")
    output = tmp_path / f"{name}.glb"
    write_glb(output, rig_mesh(mesh, skeleton))
    assert_rigcheck_passes(output, tmp_path / "report")
    before, after = pygltflib.GLTF2().load(str(source)), pygltflib.GLTF2().load(str(output))
    assert textured_materials(after) == textured_materials(before)
    assert len(after.images) == len(before.images)
    for primitive in after.meshes[0].primitives:
        material = after.materials[primitive.material] if primitive.material is not None else None
        if material and material.pbrMetallicRoughness.baseColorTexture:
            assert primitive.attributes.TEXCOORD_0 is not None
