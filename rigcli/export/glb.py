"""Rigged glTF 2.0: the mesh's parts with their materials, one node per joint, one skin, and
optionally an animation: the looping demo clip or a motion (`rigcli.export.animation`)."""

from __future__ import annotations

import base64
import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib
import trimesh
from PIL import Image
from trimesh.visual.material import PBRMaterial, SimpleMaterial

from rigcli.export.animation import Clip, chosen_clip
from rigcli.io.atomic import atomic_output
from rigcli.io.mesh import IMAGE_FILE
from rigcli.rig import Rig, Skeleton, top_k_weights

COMPONENT_TYPES = {
    np.dtype(np.uint8): pygltflib.UNSIGNED_BYTE,
    np.dtype(np.uint16): pygltflib.UNSIGNED_SHORT,
    np.dtype(np.uint32): pygltflib.UNSIGNED_INT,
    np.dtype(np.float32): pygltflib.FLOAT,
}
ACCESSOR_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


def write_glb(
    path: str | os.PathLike, rig: Rig, max_influences: int = 4, demo_animation: bool = False,
    motion: Clip | None = None,
) -> None:
    """Write `rig` atomically as binary glTF, or as glTF JSON with embedded data when `path` ends in .gltf.

    Each vertex keeps its `max_influences` strongest joints (four per JOINTS_n/WEIGHTS_n set);
    `demo_animation` adds the demo clip, which viewers play on a loop, and `motion` that clip instead.
    """
    gltf, data = to_gltf(rig, max_influences, demo_animation, motion)
    with atomic_output(path) as temporary:
        if Path(path).suffix.lower() == ".gltf":
            gltf.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
            temporary.write_text(gltf.gltf_to_json(), encoding="utf-8")
        else:
            gltf.set_binary_blob(bytes(data))
            temporary.write_bytes(b"".join(gltf.save_to_bytes()))


def to_gltf(
    rig: Rig, max_influences: int = 4, demo_animation: bool = False, motion: Clip | None = None
) -> tuple[pygltflib.GLTF2, bytearray]:
    """The glTF document and the bytes of its one buffer (which it does not yet point to)."""
    skeleton = rig.skeleton
    joints, weights = influences(rig.dense_weights(), max_influences)
    joints = joints.astype(np.uint8 if len(skeleton) <= 256 else np.uint16)
    asset = pygltflib.Asset(generator="rigcli", version="2.0")
    builder = Builder(pygltflib.GLTF2(asset=asset, buffers=[pygltflib.Buffer()]))
    parts = rig.mesh.parts or [rig.mesh.to_trimesh()]
    slices = rig.mesh.part_slices() if rig.mesh.parts else [slice(0, len(rig.mesh.vertices))]
    primitives = [
        builder.primitive(part, rig.mesh.vertices[span], joints[span], weights[span])
        for part, span in zip(parts, slices)
        if len(part.vertices)  # glTF accessors cannot be empty
    ]
    gltf = builder.gltf
    gltf.meshes.append(pygltflib.Mesh(name=rig.mesh.name, primitives=primitives))

    gltf.nodes = joint_nodes(skeleton)
    gltf.nodes.append(pygltflib.Node(name=rig.mesh.name, mesh=0, skin=0))
    gltf.skins.append(
        pygltflib.Skin(
            joints=list(range(len(skeleton))),
            skeleton=skeleton.root,
            inverseBindMatrices=builder.accessor(inverse_bind_matrices(skeleton)),
        )
    )
    # The mesh node sits at the top with no transform: glTF skinning ignores a skinned node's transform.
    gltf.scenes.append(pygltflib.Scene(nodes=[skeleton.root, len(skeleton)]))
    gltf.scene = 0
    clip = chosen_clip(skeleton, demo_animation, motion)
    if clip is not None:
        # Joint nodes carry no rest rotation, so the clip's rest-frame rotations are their local ones.
        channels = [(int(j), "rotation", clip.rotations[:, j]) for j in clip.rotating()]
        channels += [(int(j), "translation", clip.translations[:, j]) for j in clip.translating(skeleton)]
        gltf.animations.append(builder.animation(clip.name, clip.times, channels))
    gltf.buffers[0].byteLength = len(builder.data)
    return gltf, builder.data


def influences(weights: np.ndarray, max_influences: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint indices and float32 weights `(V, 4n)` for JOINTS_0..n-1 / WEIGHTS_0..n-1.

    Each row holds the vertex's strongest `max_influences` joints, sums to 1 in float32, and fills
    unused slots with joint 0 at weight 0.
    """
    if max_influences < 1:
        raise ValueError(f"max_influences must be at least 1, got {max_influences}")
    index, top = top_k_weights(weights, max_influences)
    padding = ((0, 0), (0, -index.shape[1] % 4))
    index, top = np.pad(index, padding), np.pad(top, padding).astype(np.float32)
    index[top == 0] = 0
    # Rounding to float32 leaves sums a few ulps off 1; the largest weight (column 0) absorbs it.
    top[:, 0] += (1.0 - top.astype(np.float64).sum(axis=1)).astype(np.float32)
    return index, top


def joint_nodes(skeleton: Skeleton) -> list[pygltflib.Node]:
    """One node per joint, in skeleton order, at its rest offset from its parent with no rotation."""
    parent_positions = np.where(
        (skeleton.parents >= 0)[:, None], skeleton.joints[skeleton.parents], 0.0
    )
    offsets = skeleton.joints - parent_positions
    return [
        pygltflib.Node(name=name, translation=offset.tolist(), children=skeleton.children(j).tolist())
        for j, (name, offset) in enumerate(zip(skeleton.names, offsets))
    ]


def inverse_bind_matrices(skeleton: Skeleton) -> np.ndarray:
    """`(J,16)` float32 inverses of the joints' world matrices, each flattened column-major as glTF wants."""
    world = np.tile(np.eye(4), (len(skeleton), 1, 1))
    world[:, :3, 3] = skeleton.joints
    inverse = np.linalg.inv(world)
    return inverse.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32)


def unit_normals(part: trimesh.Trimesh) -> np.ndarray:
    """The part's vertex normals as float32 unit vectors; vertices without one (no faces) get +Y."""
    normals = np.asarray(part.vertex_normals, np.float64)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    valid = np.isfinite(length) & (length > 1e-12)
    return np.where(valid, normals / np.where(valid, length, 1.0), (0.0, 1.0, 0.0)).astype(np.float32)


def vertex_colors(visual: trimesh.visual.base.Visuals) -> np.ndarray | None:
    """Per-vertex colours, from colour visuals or the `color` attribute glTF textured meshes carry."""
    if visual.kind == "vertex":
        return np.asarray(visual.vertex_colors)
    colors = getattr(visual, "vertex_attributes", {}).get("color")
    return None if colors is None else np.asarray(colors)


# The image files glTF carries, by their first bytes.
MIME_TYPES = {b"\xff\xd8\xff": "image/jpeg", b"\x89PNG\r\n\x1a\n": "image/png"}


def image_key(image: Image.Image) -> bytes | int:
    """What tells images apart: the file an image was read from, so its copies are one image."""
    return image.info.get(IMAGE_FILE) or id(image)


def encode_image(image: Image.Image) -> tuple[bytes, str]:
    """Image file bytes and MIME type: the file the image was read from when it is a JPEG or PNG,
    else a JPEG kept at its quantization or a PNG."""
    original = image.info.get(IMAGE_FILE)
    if original is not None:
        for magic, mime_type in MIME_TYPES.items():
            if original.startswith(magic):
                return original, mime_type
    stream = io.BytesIO()
    if image.format == "JPEG":
        image.save(stream, format="JPEG", quality="keep")
        return stream.getvalue(), "image/jpeg"
    if image.mode not in ("L", "LA", "RGB", "RGBA"):
        image = image.convert("RGBA")
    image.save(stream, format="PNG")
    return stream.getvalue(), "image/png"


@dataclass
class Builder:
    """A glTF document under construction and the bytes of its single buffer."""

    gltf: pygltflib.GLTF2
    data: bytearray = field(default_factory=bytearray)
    materials: dict[int, int] = field(default_factory=dict)
    textures: dict[bytes | int, int] = field(default_factory=dict)

    def view(self, payload: bytes, target: int | None = None) -> int:
        self.data += bytes(-len(self.data) % 4)
        self.gltf.bufferViews.append(
            pygltflib.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(payload), target=target)
        )
        self.data += payload
        return len(self.gltf.bufferViews) - 1

    def accessor(
        self, array: np.ndarray, target: int | None = None, normalized: bool = False, bounds: bool = False
    ) -> int:
        array = np.ascontiguousarray(array)
        accessor = pygltflib.Accessor(
            bufferView=self.view(array.tobytes(), target),
            componentType=COMPONENT_TYPES[array.dtype],
            count=len(array),
            type=ACCESSOR_TYPES[1 if array.ndim == 1 else array.shape[1]],
            normalized=normalized,
        )
        if bounds:  # glTF wants lists, scalars included
            accessor.min = np.atleast_1d(array.min(axis=0)).tolist()
            accessor.max = np.atleast_1d(array.max(axis=0)).tolist()
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1

    def animation(
        self, name: str, times: np.ndarray, channels: list[tuple[int, str, np.ndarray]]
    ) -> pygltflib.Animation:
        """An animation taking each (node, "rotation" or "translation", values (K,4) or (K,3)) of
        `channels` through its values at `times` (K,)."""
        # Animation inputs must state their bounds; one serves every sampler.
        keyframes = self.accessor(times.astype(np.float32), bounds=True)
        samplers = [
            pygltflib.AnimationSampler(input=keyframes, output=self.accessor(values.astype(np.float32)))
            for _, _, values in channels
        ]
        targets = [pygltflib.AnimationChannelTarget(node=node, path=path) for node, path, _ in channels]
        channels = [pygltflib.AnimationChannel(sampler=i, target=target) for i, target in enumerate(targets)]
        return pygltflib.Animation(name=name, samplers=samplers, channels=channels)

    def primitive(
        self, part: trimesh.Trimesh, positions: np.ndarray, joints: np.ndarray, weights: np.ndarray
    ) -> pygltflib.Primitive:
        attributes = pygltflib.Attributes(
            POSITION=self.accessor(positions.astype(np.float32), pygltflib.ARRAY_BUFFER, bounds=True),
            NORMAL=self.accessor(unit_normals(part), pygltflib.ARRAY_BUFFER),
        )
        for n in range(joints.shape[1] // 4):
            columns = slice(4 * n, 4 * n + 4)
            setattr(attributes, f"JOINTS_{n}", self.accessor(joints[:, columns], pygltflib.ARRAY_BUFFER))
            setattr(attributes, f"WEIGHTS_{n}", self.accessor(weights[:, columns], pygltflib.ARRAY_BUFFER))

        visual = part.visual
        uv = getattr(visual, "uv", None)
        if uv is not None and len(uv) == len(positions):
            # trimesh puts V=0 at the image's bottom row, glTF at its top.
            flipped = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]).astype(np.float32)
            attributes.TEXCOORD_0 = self.accessor(flipped, pygltflib.ARRAY_BUFFER)
        colors = vertex_colors(visual)
        if colors is not None and len(colors) == len(positions):
            normalized = colors.dtype == np.uint8
            colors = colors if normalized else colors.astype(np.float32)
            attributes.COLOR_0 = self.accessor(colors, pygltflib.ARRAY_BUFFER, normalized=normalized)

        material = getattr(visual, "material", None)
        primitive = pygltflib.Primitive(
            attributes=attributes, material=None if material is None else self.material(material)
        )
        if len(part.faces) == 0:  # a point cloud part: glTF has no empty index lists
            primitive.mode = pygltflib.POINTS
            return primitive
        # uint16 index 65535 is reserved (primitive restart), so it only serves up to 65535 vertices.
        index_type = np.uint16 if len(positions) <= 0xFFFF else np.uint32
        indices = np.asarray(part.faces).reshape(-1).astype(index_type)
        primitive.indices = self.accessor(indices, pygltflib.ELEMENT_ARRAY_BUFFER)
        return primitive

    def material(self, material: PBRMaterial | SimpleMaterial) -> int:
        if id(material) in self.materials:
            return self.materials[id(material)]
        if isinstance(material, PBRMaterial):
            pbr = material
        else:
            pbr = material.to_pbr()
            pbr.name = material.name
            # MTL-style materials are dielectric; glTF's default metallic factor would be 1.
            pbr.metallicFactor = 0.0
        base_color = pbr.baseColorFactor  # trimesh keeps it as uint8 RGBA
        base_color = [1.0] * 4 if base_color is None else trimesh.visual.color.to_float(base_color).tolist()
        emissive = [0.0] * 3 if pbr.emissiveFactor is None else np.asarray(pbr.emissiveFactor, float).tolist()
        texture = self.texture
        self.gltf.materials.append(
            pygltflib.Material(
                name=pbr.name,
                pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                    baseColorFactor=base_color,
                    metallicFactor=1.0 if pbr.metallicFactor is None else float(pbr.metallicFactor),
                    roughnessFactor=1.0 if pbr.roughnessFactor is None else float(pbr.roughnessFactor),
                    baseColorTexture=texture(pbr.baseColorTexture, pygltflib.TextureInfo),
                    metallicRoughnessTexture=texture(pbr.metallicRoughnessTexture, pygltflib.TextureInfo),
                ),
                normalTexture=texture(pbr.normalTexture, pygltflib.NormalMaterialTexture),
                occlusionTexture=texture(pbr.occlusionTexture, pygltflib.OcclusionTextureInfo),
                emissiveTexture=texture(pbr.emissiveTexture, pygltflib.TextureInfo),
                emissiveFactor=emissive,
                alphaMode=pbr.alphaMode or pygltflib.OPAQUE,
                alphaCutoff=pbr.alphaCutoff if pbr.alphaMode == pygltflib.MASK else None,
                doubleSided=bool(pbr.doubleSided),
            )
        )
        self.materials[id(material)] = len(self.gltf.materials) - 1
        return self.materials[id(material)]

    def texture(self, image: Image.Image | None, info: type) -> object | None:
        """A texture reference of class `info`, adding the image to the buffer the first time it is seen."""
        if image is None:
            return None
        key = image_key(image)
        if key not in self.textures:
            payload, mime_type = encode_image(image)
            self.gltf.images.append(pygltflib.Image(bufferView=self.view(payload), mimeType=mime_type))
            self.gltf.textures.append(pygltflib.Texture(source=len(self.gltf.images) - 1))
            self.textures[key] = len(self.gltf.textures) - 1
        return info(index=self.textures[key])
