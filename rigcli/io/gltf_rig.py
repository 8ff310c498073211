"""An artist rig read back from a skinned glTF/GLB: mesh, skeleton and weights in the bind pose.

A skin's vertices and its joints' bind positions (the inverses of the inverse bind matrices) share
the skin's bind space. glTF means that space to be the world, but some files (Khronos' CesiumMan)
bind in a Z-up space that the joint hierarchy turns upright. When the saved pose moves every joint
by the same matrix, that matrix is the bind space's placement in the world and both are moved by
it, so the rig stands as a viewer shows the file; otherwise (a posed file) the bind space is taken
as the world. This matches the OBJ and `_rig.txt` files the training sets are converted to.
Parts that are not skinned keep their saved placement and belong wholly to the nearest joint above
them in the node tree (a sword parented to a hand), or to no joint (curation then drops the model).
Joint parents are the nearest joint above each joint in the node tree. Only the first four
influences (JOINTS_0/WEIGHTS_0) are read.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pygltflib
import scipy.sparse

from rigcli.errors import InputError, SkeletonError
from rigcli.io.mesh import buffer_bytes, load_mesh, node_world_matrices, read_accessor, transformed
from rigcli.rig import Mesh, Rig, Skeleton

# glTF primitive modes trimesh turns into triangle meshes (triangles, triangle strips).
TRIANGLE_MODES = (4, 5)
FLOAT = 5126


def read_gltf_rig(path: str | os.PathLike) -> Rig:
    """The rig of the skinned glTF/GLB at `path`; `InputError` if it has no usable skin.

    Weights are as stored, so curation sees rows that do not sum to 1, except quantized (integer)
    ones, which sum to 1 only up to rounding and are renormalized.
    """
    path = Path(path)
    mesh = load_mesh(path, bind_pose=True)
    gltf = pygltflib.GLTF2().load(str(path))
    if not gltf.skins:
        raise InputError(f"{path} has no skin: it is a mesh, not a rig")
    buffers = [buffer_bytes(gltf, buffer, path.parent) for buffer in gltf.buffers]
    world = node_world_matrices(gltf)
    joint_nodes = list(dict.fromkeys(node for skin in gltf.skins for node in skin.joints))
    column = {node: j for j, node in enumerate(joint_nodes)}
    parent_of = {child: node for node, n in enumerate(gltf.nodes) for child in n.children}
    primitives = triangle_primitives(gltf, world)
    if [len(p.vertices) for p in mesh.parts] != [gltf.accessors[p.attributes.POSITION].count for _, p in primitives]:
        raise InputError(f"cannot read {path}: its primitives do not match the mesh that was loaded")

    parts, bind, rows, cols, values = [], {}, [], [], []
    offsets = np.cumsum([0] + [len(p.vertices) for p in mesh.parts])
    for (node, primitive), part, offset in zip(primitives, mesh.parts, offsets):
        count = len(part.vertices)
        skin_index = gltf.nodes[node].skin
        if skin_index is None:
            parts.append(part)
            owner = nearest_joint(node, parent_of, column)
            if owner is not None:
                rows.append(offset + np.arange(count))
                cols.append(np.full(count, column[owner]))
                values.append(np.ones(count))
            continue
        skin = gltf.skins[skin_index]
        inverse_binds = inverse_bind_matrices(gltf, buffers, skin, path)
        placement = bind_space_placement(np.stack([world[joint] for joint in skin.joints]) @ inverse_binds)
        parts.append(transformed(part, np.broadcast_to(placement, (count, 4, 4))))
        for joint, inverse_bind in zip(skin.joints, inverse_binds):
            bind.setdefault(joint, placement @ np.linalg.inv(inverse_bind))
        influences, weights = skin_attributes(gltf, buffers, primitive, path)
        skin_columns = np.array([column[joint] for joint in skin.joints])
        rows.append(np.repeat(offset + np.arange(count), influences.shape[1]))
        cols.append(skin_columns[influences.ravel()])
        values.append(weights.ravel())

    if not bind:
        raise InputError(f"{path} has a skin but no mesh uses it")
    # A joint of a skin that no mesh uses stands where the saved pose puts it.
    positions = np.array([(bind[node] if node in bind else world[node])[:3, 3] for node in joint_nodes])
    parents = [column.get(nearest_joint(parent_of.get(node), parent_of, column), -1) for node in joint_nodes]
    try:
        skeleton = Skeleton(positions, np.array(parents), unique_names(gltf, joint_nodes))
    except SkeletonError as error:
        raise InputError(f"{path}: the skin's joints are not one tree: {error}") from None
    weights = scipy.sparse.csr_matrix(
        (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
        shape=(len(mesh.vertices), len(joint_nodes)),
    )
    weights.eliminate_zeros()
    return Rig(Mesh.from_parts(parts, name=mesh.name), skeleton, weights)


def triangle_primitives(gltf: pygltflib.GLTF2, world: dict[int, np.ndarray]) -> list[tuple[int, pygltflib.Primitive]]:
    """(node, primitive) for each part `load_mesh` makes, in its order."""
    return [
        (node, primitive)
        for node in world
        if gltf.nodes[node].mesh is not None
        for primitive in gltf.meshes[gltf.nodes[node].mesh].primitives
        if (primitive.mode if primitive.mode is not None else 4) in TRIANGLE_MODES
    ]


def nearest_joint(node: int | None, parent_of: dict[int, int], joints: dict[int, int]) -> int | None:
    """`node` if it is a joint, else its nearest ancestor that is, else None."""
    while node is not None and node not in joints:
        node = parent_of.get(node)
    return node


def inverse_bind_matrices(
    gltf: pygltflib.GLTF2, buffers: list[bytes], skin: pygltflib.Skin, path: Path
) -> np.ndarray:
    if skin.inverseBindMatrices is None:
        # Identity matrices would put every joint at the origin: there is no bind pose to read.
        raise InputError(f"{path}: a skin has no inverse bind matrices, so its bind pose is unknown")
    return read_accessor(gltf, buffers, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)


def bind_space_placement(saved_skinning: np.ndarray) -> np.ndarray:
    """The bind space's world matrix: the saved pose's skinning matrices `(J,4,4)` when they are all
    one matrix (the file is saved in its bind pose), else the identity."""
    # Float32 files agree to about 1e-7 of their size; any real pose differs by far more.
    tolerance = 1e-5 * (1.0 + np.abs(saved_skinning[:, :3, 3]).max())
    if np.abs(saved_skinning - saved_skinning[0]).max() <= tolerance:
        return saved_skinning[0]
    return np.eye(4)


def skin_attributes(
    gltf: pygltflib.GLTF2, buffers: list[bytes], primitive: pygltflib.Primitive, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """JOINTS_0 (indices into the skin's joints) and WEIGHTS_0 of a skinned primitive, (V,4) each."""
    attributes = primitive.attributes
    if attributes.JOINTS_0 is None or attributes.WEIGHTS_0 is None:
        raise InputError(f"{path}: a skinned primitive has no JOINTS_0/WEIGHTS_0")
    influences = read_accessor(gltf, buffers, attributes.JOINTS_0).astype(np.int64)
    weights = read_accessor(gltf, buffers, attributes.WEIGHTS_0)
    if gltf.accessors[attributes.WEIGHTS_0].componentType != FLOAT:
        weights = weights / weights.sum(axis=1, keepdims=True).clip(min=1e-12)
    return influences, weights


def unique_names(gltf: pygltflib.GLTF2, nodes: list[int]) -> list[str]:
    """Node names, made unique and non-empty with the node index where they are not."""
    names = [gltf.nodes[node].name or f"node{node}" for node in nodes]
    return [name if names.count(name) == 1 else f"{name}_{node}" for name, node in zip(names, nodes)]
