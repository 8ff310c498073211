"""Run as a script by `rigcli.io.mesh.read_fbx`: read an FBX file with ufbx and pickle its parts to stdout.

`python fbx_child.py FILE bind|saved`. It imports numpy and ufbx only, not rigcli, so it starts fast.
"""

from __future__ import annotations

import os
import pickle
import sys
from pathlib import Path

import numpy as np
import ufbx


def fbx_child(path: str, bind_pose: bool) -> None:
    """Runs in the child: pickles the scene's parts to stdout and exits without any cleanup.

    ufbx 0.0.5 hands out its cached wrappers without taking a reference, so one reached twice (a
    material shared by meshes) is freed while in use, and freeing the scene crashes; every wrapper
    read is therefore kept in `held` and the process ends with `os._exit`, which frees nothing.
    """
    held: list = []

    def hold(wrapper):
        held.append(wrapper)
        return wrapper

    scene = ufbx.load_file(
        path,
        target_axes=ufbx.axes_right_handed_y_up,
        target_unit_meters=1.0,
        space_conversion=ufbx.SpaceConversion.ADJUST_TRANSFORMS,
        evaluate_skinning=not bind_pose,
    )
    meshes = hold(scene.meshes)
    parts, skinned = [], False
    for mesh_index in range(len(meshes)):
        mesh = hold(meshes[mesh_index])
        rigged = len(hold(mesh.skin_deformers)) > 0
        skinned |= rigged
        posed = rigged and not bind_pose
        position = hold(mesh.skinned_position if posed else mesh.vertex_position)
        points = np.array(memoryview(hold(position.values)), np.float64)
        corner_points = np.fromiter(hold(position.indices), np.int64)
        uv_attribute = hold(mesh.vertex_uv)
        uvs, corner_uvs = None, np.zeros_like(corner_points)
        if uv_attribute.exists:
            uvs = np.array(memoryview(hold(uv_attribute.values)), np.float64)
            corner_uvs = np.fromiter(hold(uv_attribute.indices), np.int64)
        triangles, polygon = fan_triangles(np.array(memoryview(hold(mesh.faces)), np.int64))
        polygon_material = np.fromiter(hold(mesh.face_material), np.int64)
        triangle_material = polygon_material[polygon] if len(polygon_material) else np.zeros(len(triangles), np.int64)
        materials = hold(mesh.materials)
        looks = [fbx_material(hold(materials[i]), hold, Path(path).parent) for i in range(len(materials))]
        instances = hold(mesh.instances)
        for instance_index in range(len(instances)):
            to_world = hold(instances[instance_index]).geometry_to_world
            matrix = np.array([to_world.c0, to_world.c1, to_world.c2, to_world.c3]).T
            # evaluated skinning is already in world space unless ufbx says it is local
            local = not posed or mesh.skinned_is_local
            world = points @ matrix[:, :3].T + matrix[:, 3] if local else points
            for material in np.unique(triangle_material):
                corners = triangles[triangle_material == material].ravel()
                keys, faces = np.unique(
                    np.stack([corner_points[corners], corner_uvs[corners]], axis=1), axis=0, return_inverse=True
                )
                color, image = looks[material] if material < len(looks) else (np.ones(4), None)
                parts.append({
                    "vertices": world[keys[:, 0]],
                    "faces": faces.reshape(-1, 3),
                    "uv": uvs[keys[:, 1]] if uvs is not None else None,
                    "color": color,
                    "image": image,
                })
    sys.stdout.buffer.write(pickle.dumps((parts, skinned)))
    sys.stdout.flush()
    os._exit(0)


def fan_triangles(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner indices (T,3) of each polygon `(first corner, corner count)` split as a fan, and the polygon of each."""
    first, count = faces[:, 0], faces[:, 1]
    fans = (count - 2).clip(min=0)
    polygon = np.repeat(np.arange(len(faces)), fans)
    step = np.arange(len(polygon)) - np.repeat(np.cumsum(fans) - fans, fans) + 1
    start = first[polygon]
    return np.stack([start, start + step, start + step + 1], axis=1), polygon


def fbx_material(material: ufbx.Material, hold, folder: Path) -> tuple[np.ndarray, bytes | None]:
    """Base colour RGBA and the base colour texture's image bytes (embedded, or the file it names)."""
    base = hold(hold(material.pbr).base_color)
    value = base.value_vec4
    texture = hold(base.texture)
    image = None
    if texture is not None:
        image = texture.content or None
        for name in (texture.absolute_filename, texture.relative_filename):
            if image is None and name and (folder / name).is_file():
                image = (folder / name).read_bytes()
    return np.array(value), image


if __name__ == "__main__":
    fbx_child(sys.argv[1], sys.argv[2] == "bind")
