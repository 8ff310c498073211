"""Read a mesh file into a `Mesh`: one part per geometry instance, placed in the file's world frame.

OBJ, PLY, STL, OFF and GLB/glTF are read with trimesh, FBX with ufbx. Vertex order is the file's
(no merging or reordering), so rig files written against an OBJ still index the right vertices.
An already-rigged input (a glTF skin, an FBX skin deformer) is taken in the pose it is saved in,
the pose a viewer shows; its old skin and animations are dropped.
"""

from __future__ import annotations

import io
import logging
import os
import pickle
import re
import subprocess
import sys
import urllib.parse
from pathlib import Path

import numpy as np
import PIL.Image
import pygltflib
import trimesh

from rigcli.choices import SUPPORTED_EXTENSIONS
from rigcli.errors import InputError
from rigcli.rig import Mesh

log = logging.getLogger("rigcli")

MAX_FACES = 5_000_000
FLAT_RATIO = 1e-4
# The `PIL.Image.info` key under which a texture keeps the bytes of the file it was read from, so a
# writer embeds them unchanged; copies of an image lose its format but keep its info.
IMAGE_FILE = "rigcli.file"
# An OBJ face corner (vertex, texture or normal) numbered 0: OBJ counts from 1, and back from -1.
OBJ_ZERO_INDEX = re.compile(rb"^[ \t]*f[ \t](?:[^\n]*?[ \t/])?[-+]?0+(?=[ \t/\r\n]|$)", re.MULTILINE)


def load_mesh(path: str | os.PathLike, bind_pose: bool = False) -> Mesh:
    """Load the mesh at `path`, raising `InputError` with one sentence naming the file if unusable.

    `bind_pose=True` takes a rigged input in its bind pose (the geometry as stored; for glTF that is
    the skin's bind space, which is not always the world frame) instead of the pose it is saved in. Units and frame are the file's, except FBX: see `read_fbx`.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"input {path} does not exist")
    if path.is_dir():
        raise InputError(f"input {path} is a folder, not a mesh file")
    extension = path.suffix.lower()
    if extension not in SUPPORTED_EXTENSIONS:
        raise InputError(
            f"input {path} has unsupported extension {extension or '(none)'!r}; "
            f"supported: {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    try:
        if extension == ".fbx":
            parts = read_fbx(path, bind_pose)
        elif extension in (".glb", ".gltf"):
            parts = read_gltf(path, bind_pose)
        else:
            if extension == ".obj":
                check_obj_indices(path)
            parts = read_trimesh_scene(path)
    except InputError:
        raise
    except Exception as error:  # loaders raise anything on a corrupt file
        reason = str(error) or type(error).__name__
        raise InputError(f"cannot read {path}: the file is unreadable or corrupt ({reason})") from error
    if not sum(len(part.vertices) for part in parts):
        raise InputError(f"input {path} contains no vertices (is it really a {path.suffix} mesh?)")
    return validated(Mesh.from_parts(parts, name=path.stem), path)


def check_obj_indices(path: Path) -> None:
    """trimesh takes a face index 0 as -1, the last vertex, and so rigs another mesh: refuse it."""
    match = OBJ_ZERO_INDEX.search(path.read_bytes())
    if match is not None:
        line = match.string.count(b"\n", 0, match.start()) + 1
        raise InputError(
            f"{path}:{line}: face index 0; OBJ indices start at 1 (negative ones count back from the last vertex)"
        )


def check_finite(vertices: np.ndarray, path: Path) -> None:
    """Before any arithmetic on them, which would only spread the NaN."""
    if not np.isfinite(vertices).all():
        raise InputError(f"input {path} has vertex coordinates that are NaN or infinite")


def validated(mesh: Mesh, path: Path) -> Mesh:
    """`mesh` unchanged, or `InputError` if nothing can be rigged on it."""
    if len(mesh.faces) == 0:
        raise InputError(f"input {path} has vertices but no faces: it is a point cloud, not a mesh")
    if len(mesh.faces) > MAX_FACES:
        raise InputError(f"input {path} has {len(mesh.faces):,} faces, more than the {MAX_FACES:,} supported")
    check_finite(mesh.vertices, path)
    if mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices):
        raise InputError(f"input {path} has faces that refer to vertices that do not exist")
    extent = np.ptp(mesh.vertices, axis=0)
    corners = mesh.vertices[mesh.faces]
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    if not (area > 0).any():
        raise InputError(f"input {path} is degenerate: every face has zero area")
    if extent.min() < FLAT_RATIO * extent.max():
        raise InputError(f"input {path} is flat (a plane, not a solid); there is nothing to articulate")
    return mesh


def read_trimesh_scene(path: Path) -> list[trimesh.Trimesh]:
    """The triangle meshes of a file trimesh reads, each moved by its node's world transform."""
    scene = trimesh.load(path, process=False, force="scene")
    parts = []
    for node in scene.graph.nodes_geometry:
        matrix, name = scene.graph[node]
        geometry = scene.geometry[name]
        check_finite(geometry.vertices, path)
        if isinstance(geometry, trimesh.Trimesh):
            parts.append(transformed(geometry, np.broadcast_to(matrix, (len(geometry.vertices), 4, 4))))
        elif isinstance(geometry, trimesh.PointCloud) and len(geometry.vertices):
            parts.append(trimesh.Trimesh(geometry.vertices, np.zeros((0, 3), np.int64), process=False))
    return parts


def transformed(part: trimesh.Trimesh, matrices: np.ndarray) -> trimesh.Trimesh:
    """A copy of `part` with vertex i moved by `matrices[i]` (4,4): rigid placement or skinning."""
    linear, offset = matrices[:, :3, :3], matrices[:, :3, 3]
    vertices = np.einsum("vij,vj->vi", linear, part.vertices) + offset
    keep_image_files(part.visual)
    faces = np.asarray(part.faces)
    if np.linalg.det(linear[0]) < 0 and (matrices == matrices[0]).all():
        faces = faces[:, ::-1]  # a mirroring placement turns faces inside out; keep them outward
    # normals move by the inverse transpose, so they stay normal under non-uniform scale
    normals = np.einsum("vji,vj->vi", np.linalg.inv(linear), part.vertex_normals)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True).clip(min=1e-12)
    return trimesh.Trimesh(
        vertices, faces, vertex_normals=normals, visual=part.visual.copy(), process=False
    )


def material_images(material: object) -> list[PIL.Image.Image]:
    """The texture images of a trimesh material (simple or PBR)."""
    names = ("image", "baseColorTexture", "metallicRoughnessTexture", "normalTexture", "occlusionTexture",
             "emissiveTexture")
    return [image for name in names if isinstance(image := getattr(material, name, None), PIL.Image.Image)]


def keep_image_files(visual: trimesh.visual.base.Visuals) -> None:
    """Note in each texture the file it was decoded from (trimesh opens them from memory), before a copy loses it."""
    for image in material_images(getattr(visual, "material", None)):
        stream = getattr(image, "fp", None)
        if IMAGE_FILE not in image.info and image.format in ("JPEG", "PNG") and isinstance(stream, io.BytesIO):
            image.info[IMAGE_FILE] = stream.getvalue()


# glTF: trimesh reads geometry and materials; the node and skin math is done here from the file.

# trimesh makes one geometry per primitive, in file order, for these modes (points, lines, triangles,
# triangle strips) and skips the others.
TRIMESH_GLTF_MODES = (0, 1, 4, 5)
COMPONENT_TYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read_gltf(path: Path, bind_pose: bool) -> list[trimesh.Trimesh]:
    """Each primitive of each mesh node of the default scene, in world space.

    A skinned mesh node's own transform is ignored, as the glTF spec says; its vertices are either
    kept as stored (`bind_pose`) or linear-blend skinned with the saved joint node transforms.
    """
    if path.suffix.lower() == ".glb":
        check_glb_chunks(path)
    gltf = pygltflib.GLTF2().load(str(path))
    warn_missing_images(gltf, path)
    geometries = list(trimesh.load(path, process=False, force="scene").geometry.values())
    primitives = [
        (index, primitive)
        for index, mesh in enumerate(gltf.meshes)
        for primitive in mesh.primitives
        if (primitive.mode if primitive.mode is not None else 4) in TRIMESH_GLTF_MODES
    ]
    if len(primitives) != len(geometries):
        raise InputError(f"cannot read {path}: its primitives do not match what trimesh loaded")
    by_mesh: dict[int, list[tuple[pygltflib.Primitive, trimesh.Trimesh]]] = {}
    for (index, primitive), geometry in zip(primitives, geometries):
        check_finite(geometry.vertices, path)
        if isinstance(geometry, trimesh.Trimesh):
            by_mesh.setdefault(index, []).append((primitive, geometry))

    world = node_world_matrices(gltf)
    buffers = [buffer_bytes(gltf, buffer, path.parent) for buffer in gltf.buffers] if gltf.skins else []
    parts = []
    for node, matrix in world.items():
        mesh_index, skin = gltf.nodes[node].mesh, gltf.nodes[node].skin
        for primitive, geometry in by_mesh.get(mesh_index, []):
            count = len(geometry.vertices)
            if skin is None:
                matrices = np.broadcast_to(matrix, (count, 4, 4))
            elif bind_pose:
                matrices = np.broadcast_to(np.eye(4), (count, 4, 4))
            else:
                matrices = skinning_matrices(gltf, buffers, gltf.skins[skin], primitive, world)
            parts.append(transformed(geometry, matrices))
    if gltf.skins or gltf.animations:
        log.warning(
            "%s: the file's %d skin(s) and %d animation(s) are dropped; the mesh is taken in its %s",
            path.name, len(gltf.skins), len(gltf.animations), "bind pose" if bind_pose else "saved pose",
        )
    return parts


def check_glb_chunks(path: Path) -> None:
    """Readers allocate what a GLB chunk header claims, so a corrupt length could ask for gigabytes: check each fits."""
    size = path.stat().st_size
    with path.open("rb") as stream:
        header = stream.read(12)
        if len(header) < 12 or header[:4] != b"glTF":
            raise InputError(f"cannot read {path}: the file is unreadable or corrupt (no GLB header)")
        offset = 12
        while offset < size:
            chunk = stream.read(8)
            length = int.from_bytes(chunk[:4], "little")
            if len(chunk) < 8 or offset + 8 + length > size:
                raise InputError(f"cannot read {path}: the file is unreadable or corrupt (a GLB chunk overruns it)")
            offset = stream.seek(length, os.SEEK_CUR)


def node_world_matrices(gltf: pygltflib.GLTF2) -> dict[int, np.ndarray]:
    """World matrix (4,4) of every node reachable from the default scene."""
    scene = gltf.scenes[gltf.scene or 0] if gltf.scenes else None
    roots = scene.nodes if scene is not None else range(len(gltf.nodes))
    world: dict[int, np.ndarray] = {}
    stack = [(node, np.eye(4)) for node in roots]
    while stack:
        node, parent = stack.pop()
        world[node] = parent @ local_matrix(gltf.nodes[node])
        stack.extend((child, world[node]) for child in gltf.nodes[node].children)
    return world


def local_matrix(node: pygltflib.Node) -> np.ndarray:
    if node.matrix is not None:
        return np.asarray(node.matrix, np.float64).reshape(4, 4).T  # glTF stores column-major
    x, y, z, w = node.rotation if node.rotation is not None else (0.0, 0.0, 0.0, 1.0)
    matrix = trimesh.transformations.quaternion_matrix([w, x, y, z])
    matrix[:3, :3] *= np.asarray(node.scale if node.scale is not None else (1.0, 1.0, 1.0))
    matrix[:3, 3] = node.translation if node.translation is not None else (0.0, 0.0, 0.0)
    return matrix


def skinning_matrices(
    gltf: pygltflib.GLTF2,
    buffers: list[bytes],
    skin: pygltflib.Skin,
    primitive: pygltflib.Primitive,
    world: dict[int, np.ndarray],
) -> np.ndarray:
    """Per-vertex blended matrices (V,4,4): sum of weight x joint world matrix x inverse bind matrix."""
    if skin.inverseBindMatrices is not None:
        inverse_bind = read_accessor(gltf, buffers, skin.inverseBindMatrices).reshape(-1, 4, 4)
        inverse_bind = inverse_bind.transpose(0, 2, 1)  # column-major
    else:
        inverse_bind = np.broadcast_to(np.eye(4), (len(skin.joints), 4, 4))
    joint_matrices = np.stack([world[joint] for joint in skin.joints]) @ inverse_bind
    joints = read_accessor(gltf, buffers, primitive.attributes.JOINTS_0).astype(np.int64)
    weights = read_accessor(gltf, buffers, primitive.attributes.WEIGHTS_0)
    weights = weights / weights.sum(axis=1, keepdims=True).clip(min=1e-12)
    return np.einsum("vk,vkij->vij", weights, joint_matrices[joints])


def read_accessor(gltf: pygltflib.GLTF2, buffers: list[bytes], index: int) -> np.ndarray:
    """Accessor `index` as a float64 array (count, components), normalized integers mapped to [0,1]."""
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    dtype = np.dtype(COMPONENT_TYPES[accessor.componentType])
    width = TYPE_SIZES[accessor.type]
    data = np.ndarray(
        (accessor.count, width),
        dtype,
        buffers[view.buffer],
        offset=(view.byteOffset or 0) + (accessor.byteOffset or 0),
        strides=(view.byteStride or dtype.itemsize * width, dtype.itemsize),
    )
    if accessor.normalized:
        return data / np.iinfo(dtype).max
    return data.astype(np.float64)


def warn_missing_images(gltf: pygltflib.GLTF2, path: Path) -> None:
    """trimesh drops a texture whose image file is missing without a word; say so."""
    for image in gltf.images:
        if image.uri and not image.uri.startswith("data:"):
            if not (path.parent / urllib.parse.unquote(image.uri)).is_file():
                log.warning("%s: texture image %s is missing; the model is rigged without it", path.name, image.uri)


def buffer_bytes(gltf: pygltflib.GLTF2, buffer: pygltflib.Buffer, folder: Path) -> bytes:
    if buffer.uri is None:
        return gltf.binary_blob()
    if buffer.uri.startswith("data:"):
        return gltf.decode_data_uri(buffer.uri)
    return (folder / urllib.parse.unquote(buffer.uri)).read_bytes()


# FBX: ufbx 0.0.5's bindings can crash the interpreter (freeing scenes, stale wrappers), so the file is
# read in a child process (`fbx_child.py`) that hands back plain arrays, and a crash there is only a failed read.


def read_fbx(path: Path, bind_pose: bool) -> list[trimesh.Trimesh]:
    """FBX meshes in a right-handed Y-up frame in metres, one part per mesh instance and material.

    This is the frame and unit the FBX writer uses, so a file read here and written back lines up.
    Blender's Z-up exports come out as (x, z, -y); centimetre files are scaled by 0.01.
    Polygons are fan-triangulated; vertices are split only where UVs differ.
    """
    child = subprocess.run(
        [sys.executable, str(FBX_CHILD), str(path), "bind" if bind_pose else "saved"], capture_output=True
    )
    if child.returncode != 0:
        lines = child.stderr.decode(errors="replace").strip().splitlines()
        reason = lines[-1].removeprefix("ufbx.").split(": ", 1)[-1] if lines else "the FBX reader crashed on it"
        raise InputError(f"cannot read {path}: the file is unreadable or corrupt FBX ({reason})")
    parts, skinned = pickle.loads(child.stdout)
    if skinned:
        log.warning(
            "%s: the file's skin and animations are dropped; the mesh is taken in its %s",
            path.name, "bind pose" if bind_pose else "saved pose",
        )
    return [fbx_part(**part) for part in parts]


# The child is a script that imports numpy and ufbx only, so it starts in a fraction of rigcli's import time.
FBX_CHILD = Path(__file__).with_name("fbx_child.py")


def fbx_part(
    vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None, color: np.ndarray, image: bytes | None
) -> trimesh.Trimesh:
    texture = None
    if image:
        texture = PIL.Image.open(io.BytesIO(image))
        texture.info[IMAGE_FILE] = image
    material = trimesh.visual.material.PBRMaterial(baseColorFactor=color, baseColorTexture=texture,
                                                    metallicFactor=0.0)  # FBX colours are dielectric
    visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    return trimesh.Trimesh(vertices, faces, visual=visual, process=False)
