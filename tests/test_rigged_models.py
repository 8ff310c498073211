"""Every development model rigged with its own skeleton opens, binds and poses in real consumers."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh

from conftest import RIGGED, assert_rigcheck_passes, rigged_models, requires_rigcheck, requires_shared
from rigcli.export.fbx import write_fbx
from rigcli.export.glb import write_glb
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.pipeline import Rigger
from rigcli.rig import Rig

pytestmark = [requires_shared, requires_rigcheck, pytest.mark.slow]

# godot_LeftHandHumanoid.gltf names a texture, hand.png, that is not shipped beside it.
TEXTURED_ORIGINALS = ["khronos_CesiumMan.glb", "khronos_Fox.glb", "godot_platformer_player.glb"]


@functools.cache
def own_rig(name: str) -> Rig:
    """The model's OBJ rigged to its own skeleton; kept, as the GLB and the FBX test both need it."""
    mesh = load_mesh(RIGGED / f"{name}.obj")
    skeleton, _ = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    return Rigger().rig(mesh, skeleton)


@pytest.mark.parametrize("name", rigged_models())
def test_rigged_with_own_skeleton_passes_rigcheck(tmp_path: Path, name: str) -> None:
    output = tmp_path / f"{name}.glb"
    write_glb(output, own_rig(name))
    report = assert_rigcheck_passes(output, tmp_path / "report")
    assert report.count("PASS") == 3, report


@pytest.mark.parametrize("name", rigged_models())
def test_rigged_with_own_skeleton_passes_rigcheck_as_fbx(tmp_path: Path, name: str) -> None:
    output = tmp_path / f"{name}.fbx"
    write_fbx(output, own_rig(name))
    report = assert_rigcheck_passes(output, tmp_path / "report")
    # the glTF validator and three.js skip FBX; Blender imports, weighs and poses it
    assert report.count("PASS") == 1 and "FAIL" not in report, report


def textured_materials(gltf: pygltflib.GLTF2) -> int:
    return sum(1 for m in gltf.materials if m.pbrMetallicRoughness and m.pbrMetallicRoughness.baseColorTexture)


def looks(parts: list[trimesh.Trimesh]) -> set[tuple]:
    """The distinct (base colour, texture digest) pairs of the parts; each textured part must have UVs."""
    found = set()
    for part in parts:
        material = getattr(part.visual, "material", None)
        image = getattr(material, "baseColorTexture", None)
        if image is not None:
            assert part.visual.uv is not None and len(part.visual.uv) == len(part.vertices)
        color = getattr(material, "baseColorFactor", None)
        found.add((
            # an unset base colour is white
            tuple(trimesh.visual.color.to_rgba([255] * 4 if color is None else color).tolist()),
            None if image is None else hashlib.sha1(np.asarray(image).tobytes()).hexdigest(),
        ))
    return found


@pytest.mark.parametrize("original", TEXTURED_ORIGINALS)
def test_textured_original_keeps_its_textures(tmp_path: Path, original: str) -> None:
    source = RIGGED / original
    name = source.stem
    mesh = load_mesh(source)
    skeleton, _ = read_rignet(RIGGED / f"{name}_rig.txt")
    rig = Rigger().rig(mesh, skeleton)
    output = tmp_path / f"{name}.glb"
    write_glb(output, rig)
    assert_rigcheck_passes(output, tmp_path / "report")
    before, after = pygltflib.GLTF2().load(str(source)), pygltflib.GLTF2().load(str(output))
    assert textured_materials(after) == textured_materials(before)
    assert len(after.images) == len(before.images)
    for primitive in after.meshes[0].primitives:
        material = after.materials[primitive.material] if primitive.material is not None else None
        if material and material.pbrMetallicRoughness.baseColorTexture:
            assert primitive.attributes.TEXCOORD_0 is not None

    fbx = tmp_path / f"{name}.fbx"
    write_fbx(fbx, rig)
    assert_rigcheck_passes(fbx, tmp_path / "report")
    assert looks(load_mesh(fbx).parts) == looks(mesh.parts)
