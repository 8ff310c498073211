"""Rigged binary FBX: the mesh with its materials and embedded textures, one LimbNode per joint, one skin,
and optionally an animation (the demo clip or a motion, `rigcli.export.animation`) as an animation stack.

The file is Y-up in metres, the rig's own frame, and says so in GlobalSettings (UpAxis Y,
UnitScaleFactor 100 cm), so Blender, Unity, Unreal and Maya bring it in upright and at its size.
All parts go into one mesh with a material per polygon, so FBX vertex i is the rig's vertex i.
"""

from __future__ import annotations

import itertools
import os
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation
from trimesh.visual.material import PBRMaterial, SimpleMaterial

from rigcli.export.animation import Clip, chosen_clip
from rigcli.export.fbx_binary import Node, encode_file
from rigcli.export.glb import encode_image, image_key, unit_normals, vertex_colors
from rigcli.io.atomic import atomic_output
from rigcli.rig import Rig, Skeleton, top_k_weights

SCENE_ROOT = np.int64(0)
# The PBR textures that classic FBX materials have a slot (property) for.
TEXTURE_SLOTS = {
    "baseColorTexture": "DiffuseColor",
    "normalTexture": "NormalMap",
    "emissiveTexture": "EmissiveColor",
}
TICKS_PER_SECOND = 46_186_158_000  # FBX's unit of time (KTime)
TIME_MODES = {24.0: 11, 30.0: 6}  # GlobalSettings TimeMode for these frames a second; others are custom
CUSTOM_TIME_MODE = 14
LINEAR_KEYS = 0x4  # KeyAttrFlags: linear interpolation between keys


def write_fbx(
    path: str | os.PathLike, rig: Rig, max_influences: int = 4, demo_animation: bool = False,
    motion: Clip | None = None,
) -> None:
    """Write `rig` atomically as binary FBX 7.4 with its textures embedded.

    Each vertex keeps its `max_influences` strongest joints, renormalized to sum to 1.
    `demo_animation` adds the demo clip as the animation stack "demo", and `motion` that clip instead.
    """
    data = encode_file(to_fbx(rig, max_influences, demo_animation, motion), creator="rigcli")
    with atomic_output(path) as temporary:
        temporary.write_bytes(data)


def to_fbx(
    rig: Rig, max_influences: int = 4, demo_animation: bool = False, motion: Clip | None = None
) -> list[Node]:
    """The file's top-level nodes after its header."""
    if max_influences < 1:
        raise ValueError(f"max_influences must be at least 1, got {max_influences}")
    parts = rig.mesh.parts or [rig.mesh.to_trimesh()]
    scene = Scene()
    mesh_model = scene.add("Model", rig.mesh.name, "Mesh", model_body())
    scene.connect(mesh_model, SCENE_ROOT)
    part_materials = scene.materials(parts, mesh_model)
    geometry_data = geometry_body(parts, rig.mesh.vertices, part_materials)
    geometry = scene.add("Geometry", rig.mesh.name, "Mesh", geometry_data)
    scene.connect(geometry, mesh_model)
    bones = scene.skeleton(rig.skeleton)
    scene.skin(geometry, bones, rig, max_influences)
    scene.bind_pose(mesh_model, bones, rig.skeleton)
    take, length, fps = "", np.int64(0), 24.0
    clip = chosen_clip(rig.skeleton, demo_animation, motion)
    if clip is not None:
        take, length, fps = clip.name, scene.animation(clip, bones, rig.skeleton), clip.fps
    return [
        global_settings(length, fps),
        documents(),
        Node("References"),
        scene.definitions(),
        Node("Objects", children=scene.objects),
        Node("Connections", children=scene.connections),
        takes(take, length),
    ]


def properties(*entries: tuple) -> Node:
    """A Properties70 block of `P: name, type, label, flags, value...` entries."""
    return Node("Properties70", children=[Node("P", list(entry)) for entry in entries])


def global_settings(length: np.int64, fps: float = 24.0) -> Node:
    """The file's axes and unit, and its timeline: `fps` frames a second, from 0 to `length` (KTime)."""
    # Y up, Z front, X right (right-handed) and 1 unit = 100 cm, for both the file and its "original".
    axes = [("UpAxis", 1), ("UpAxisSign", 1), ("FrontAxis", 2), ("FrontAxisSign", 1), ("CoordAxis", 0),
            ("CoordAxisSign", 1), ("OriginalUpAxis", 1), ("OriginalUpAxisSign", 1)]
    settings = Node("GlobalSettings")
    settings.add("Version", 1000)
    settings.children.append(
        properties(
            *[(name, "int", "Integer", "", value) for name, value in axes],
            ("UnitScaleFactor", "double", "Number", "", 100.0),
            ("OriginalUnitScaleFactor", "double", "Number", "", 100.0),
            ("TimeMode", "enum", "", "", TIME_MODES.get(float(fps), CUSTOM_TIME_MODE)),
            ("TimeSpanStart", "KTime", "Time", "", np.int64(0)),
            ("TimeSpanStop", "KTime", "Time", "", length),
            ("CustomFrameRate", "double", "Number", "", float(fps)),
        )
    )
    return settings


def takes(name: str, length: np.int64) -> Node:
    """The Takes section: the current take, and that take's span from 0 to `length` (KTime) if any."""
    block = Node("Takes", children=[Node("Current", [name])])
    if name:
        take = block.add("Take", name)
        take.add("FileName", f"{name}.tak")
        take.add("LocalTime", np.int64(0), length)
        take.add("ReferenceTime", np.int64(0), length)
    return block


def documents() -> Node:
    block = Node("Documents")
    block.add("Count", 1)
    document = block.add("Document", np.int64(1), "Scene", "Scene")
    document.add("RootNode", SCENE_ROOT)
    return block


def model_body(translation: np.ndarray | None = None) -> list[Node]:
    entries = []
    if translation is not None:
        entries.append(("Lcl Translation", "Lcl Translation", "", "A", *map(float, translation)))
    return [Node("Version", [232]), properties(*entries)]


def matrix(transform: np.ndarray) -> np.ndarray:
    """A 4x4 column-vector matrix as FBX stores it: 16 doubles, translation at 12..14."""
    return np.ascontiguousarray(transform.T, np.float64).reshape(16)


def translation(offset: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = offset
    return transform


def layer(kind: str, name: str, mapping: str, reference: str, *data: tuple[str, np.ndarray]) -> Node:
    element = Node(kind, [0])
    element.add("Version", 101)
    element.add("Name", name)
    element.add("MappingInformationType", mapping)
    element.add("ReferenceInformationType", reference)
    for key, values in data:
        element.add(key, values)
    return element


def geometry_body(
    parts: list[trimesh.Trimesh], vertices: np.ndarray, part_materials: list[int] | None
) -> list[Node]:
    """Vertices, triangles, and layers: normals, UVs and colours per corner, a material per triangle."""
    offsets = np.cumsum([0] + [len(part.vertices) for part in parts])
    faces = np.concatenate([np.asarray(p.faces, np.int64).reshape(-1, 3) + o for p, o in zip(parts, offsets)])
    corners = faces.reshape(-1).astype(np.int32)
    polygons = faces.astype(np.int32)
    polygons[:, 2] = ~polygons[:, 2]  # a negative (bitwise inverted) index ends each polygon
    normals = np.concatenate([unit_normals(part) for part in parts]).astype(np.float64)
    corner_normals = normals[corners].reshape(-1)
    elements = [layer("LayerElementNormal", "", "ByPolygonVertex", "Direct", ("Normals", corner_normals))]
    uv = stacked([part_uv(part) for part in parts], parts, fill=(0.0, 0.0))
    if uv is not None:
        elements.append(layer("LayerElementUV", "UVMap", "ByPolygonVertex", "IndexToDirect",
                              ("UV", uv.reshape(-1)), ("UVIndex", corners)))
    color = stacked([part_colors(part) for part in parts], parts, fill=(1.0, 1.0, 1.0, 1.0))
    if color is not None:
        elements.append(layer("LayerElementColor", "Col", "ByPolygonVertex", "IndexToDirect",
                              ("Colors", color.reshape(-1)), ("ColorIndex", corners)))
    if part_materials is not None:
        per_face = np.repeat(np.asarray(part_materials, np.int32), [len(part.faces) for part in parts])
        elements.append(
            layer("LayerElementMaterial", "", "ByPolygon", "IndexToDirect", ("Materials", per_face))
        )
    layers = Node("Layer", [0])
    layers.add("Version", 100)
    for element in elements:
        entry = layers.add("LayerElement")
        entry.add("Type", element.name)
        entry.add("TypedIndex", 0)
    return [
        properties(),
        Node("GeometryVersion", [124]),
        Node("Vertices", [np.asarray(vertices, np.float64).reshape(-1)]),
        Node("PolygonVertexIndex", [polygons.reshape(-1)]),
        *elements,
        layers,
    ]


def stacked(arrays: list[np.ndarray | None], parts: list[trimesh.Trimesh], fill: tuple) -> np.ndarray | None:
    """The parts' per-vertex arrays end to end, `fill` for parts without one; None if none has one."""
    if all(array is None for array in arrays):
        return None
    filled = [np.tile(fill, (len(p.vertices), 1)) if a is None else a for a, p in zip(arrays, parts)]
    return np.concatenate(filled)


def part_uv(part: trimesh.Trimesh) -> np.ndarray | None:
    """The part's texture coordinates (V up, as FBX has them too), or None."""
    uv = getattr(part.visual, "uv", None)
    return None if uv is None or len(uv) != len(part.vertices) else np.asarray(uv, np.float64)


def part_colors(part: trimesh.Trimesh) -> np.ndarray | None:
    """The part's vertex colours as RGBA floats in [0, 1], or None."""
    colors = vertex_colors(part.visual)
    if colors is None or len(colors) != len(part.vertices):
        return None
    colors = colors / 255.0 if colors.dtype == np.uint8 else np.asarray(colors, np.float64)
    return np.pad(colors, ((0, 0), (0, 4 - colors.shape[1])), constant_values=1.0)


@dataclass
class Scene:
    """The Objects and Connections sections under construction."""

    objects: list[Node] = field(default_factory=list)
    connections: list[Node] = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)
    ids: itertools.count = field(default_factory=lambda: itertools.count(1000))
    textures: dict[bytes | int, np.int64] = field(default_factory=dict)

    def add(
        self, kind: str, name: str, subclass: str, body: list[Node], name_class: str | None = None
    ) -> np.int64:
        """A new object; FBX names carry their class after a \\x00\\x01 separator."""
        uid = np.int64(next(self.ids))
        self.objects.append(Node(kind, [uid, f"{name}\x00\x01{name_class or kind}", subclass], body))
        self.counts[kind] += 1
        return uid

    def connect(self, child: np.int64, parent: np.int64, to_property: str | None = None) -> None:
        """Object `child` belongs to `parent`, or feeds its property `to_property` (a texture, say)."""
        if to_property is None:
            self.connections.append(Node("C", ["OO", child, parent]))
        else:
            self.connections.append(Node("C", ["OP", child, parent, to_property]))

    def definitions(self) -> Node:
        block = Node("Definitions")
        block.add("Version", 100)
        block.add("Count", sum(self.counts.values()) + 1)
        block.add("ObjectType", "GlobalSettings").add("Count", 1)
        for kind, count in self.counts.items():
            block.add("ObjectType", kind).add("Count", count)
        return block

    def skeleton(self, skeleton: Skeleton) -> list[np.int64]:
        """One LimbNode model per joint at its rest offset from its parent, no rotation; their ids."""
        parent_positions = np.where((skeleton.parents >= 0)[:, None], skeleton.joints[skeleton.parents], 0.0)
        bones = []
        for name, offset in zip(skeleton.names, skeleton.joints - parent_positions):
            bone = self.add("Model", name, "LimbNode", model_body(offset))
            attribute = self.add("NodeAttribute", name, "LimbNode", [Node("TypeFlags", ["Skeleton"])])
            self.connect(attribute, bone)
            bones.append(bone)
        for joint, parent in enumerate(skeleton.parents.tolist()):
            self.connect(bones[joint], SCENE_ROOT if parent < 0 else bones[parent])
        return bones

    def skin(self, geometry: np.int64, bones: list[np.int64], rig: Rig, max_influences: int) -> None:
        """A Skin deformer with a Cluster per joint: its vertices, weights and bind matrices."""
        skin = self.add("Deformer", rig.mesh.name, "Skin", [
            Node("Version", [101]), Node("Link_DeformAcuracy", [50.0]), Node("SkinningType", ["Linear"]),
        ])
        self.connect(skin, geometry)
        index, weights = top_k_weights(rig.dense_weights(), max_influences)
        vertex = np.repeat(np.arange(len(index), dtype=np.int32), index.shape[1])
        joint, weight = index.reshape(-1), weights.reshape(-1)
        keep = weight > 0
        vertex, joint, weight = vertex[keep], joint[keep], weight[keep]
        order = np.argsort(joint, kind="stable")
        starts = np.searchsorted(joint[order], np.arange(len(bones) + 1))
        for j, (bone, name, position) in enumerate(zip(bones, rig.skeleton.names, rig.skeleton.joints)):
            mine = order[starts[j]:starts[j + 1]]
            # Transform maps the mesh (at the origin) into the bone's bind space; TransformLink is the
            # bone's bind matrix in the world.
            cluster = self.add("Deformer", name, "Cluster", [
                Node("Version", [100]),
                Node("UserData", ["", ""]),
                Node("Indexes", [vertex[mine]]),
                Node("Weights", [weight[mine]]),
                Node("Transform", [matrix(translation(-position))]),
                Node("TransformLink", [matrix(translation(position))]),
            ], name_class="SubDeformer")
            self.connect(cluster, skin)
            self.connect(bone, cluster)

    def animation(self, clip: Clip, bones: list[np.int64], skeleton: Skeleton) -> np.int64:
        """An animation stack taking each moving bone through the clip's local rotations, as keys on its
        Lcl Rotation in Euler XYZ degrees (FBX's default order: X applied first), and its translations
        on Lcl Translation. Returns the stack's length in KTime."""
        ticks = np.round(np.asarray(clip.times) * TICKS_PER_SECOND).astype(np.int64)
        stack = self.add("AnimationStack", clip.name, "", [properties(*(
            (f"{span}{end}", "KTime", "Time", "", tick)
            for span in ("Local", "Reference") for end, tick in (("Start", ticks[0]), ("Stop", ticks[-1]))))],
            name_class="AnimStack")
        layer = self.add("AnimationLayer", "BaseLayer", "", [], name_class="AnimLayer")
        self.connect(layer, stack)
        keys, joints = clip.rotations.shape[:2]
        euler = Rotation.from_quat(clip.rotations.reshape(-1, 4)).as_euler("xyz", degrees=True)
        # Unwrapped, so that keys interpolate the short way round rather than through a spin at ±180°.
        degrees = np.unwrap(euler.reshape(keys, joints, 3), period=360.0, axis=0)
        for joint in clip.rotating():
            self.curves(layer, bones[joint], "R", "Lcl Rotation", ticks, degrees[:, joint].T)
        for joint in clip.translating(skeleton):
            self.curves(layer, bones[joint], "T", "Lcl Translation", ticks, clip.translations[:, joint].T)
        return ticks[-1]

    def curves(self, layer: np.int64, bone: np.int64, name: str, target: str, ticks: np.ndarray,
               curves: np.ndarray) -> None:
        """A curve node driving the bone's property `target` through `curves` `(3,K)` (X, Y, Z) at `ticks`."""
        node = self.add("AnimationCurveNode", name, "", [properties(
            *((f"d|{axis}", "Number", "", "A", float(curve[0])) for axis, curve in zip("XYZ", curves)))],
            name_class="AnimCurveNode")
        self.connect(node, layer)
        self.connect(node, bone, target)
        for axis, curve in zip("XYZ", curves):
            uid = self.add("AnimationCurve", "", "", [
                Node("Default", [float(curve[0])]),
                Node("KeyVer", [4009]),
                Node("KeyTime", [ticks]),
                Node("KeyValueFloat", [curve.astype(np.float32)]),
                Node("KeyAttrFlags", [np.array([LINEAR_KEYS], np.int32)]),
                Node("KeyAttrDataFloat", [np.zeros(4, np.float32)]),
                Node("KeyAttrRefCount", [np.array([len(ticks)], np.int32)]),
            ], name_class="AnimCurve")
            self.connect(uid, node, f"d|{axis}")

    def bind_pose(self, mesh_model: np.int64, bones: list[np.int64], skeleton: Skeleton) -> None:
        entries = [(mesh_model, np.eye(4))] + [(b, translation(p)) for b, p in zip(bones, skeleton.joints)]
        pose = [Node("Type", ["BindPose"]), Node("Version", [100]), Node("NbPoseNodes", [len(entries)])]
        for uid, transform in entries:
            pose.append(Node("PoseNode", children=[Node("Node", [uid]), Node("Matrix", [matrix(transform)])]))
        self.add("Pose", "BindPose", "BindPose", pose)

    def materials(self, parts: list[trimesh.Trimesh], model: np.int64) -> list[int] | None:
        """Connect the parts' materials to `model`, each once; the index of each part's material.

        None when no part has a material; when some do, the others get a white default.
        """
        looks = [getattr(part.visual, "material", None) for part in parts]
        if all(look is None for look in looks):
            return None
        default = PBRMaterial(name="default", metallicFactor=0.0)
        looks = [default if look is None else look for look in looks]
        slots: dict[int, int] = {}
        for look in looks:
            if id(look) not in slots:
                slots[id(look)] = len(slots)
                self.connect(self.material(look), model)
        return [slots[id(look)] for look in looks]

    def material(self, material: PBRMaterial | SimpleMaterial) -> np.int64:
        """A Phong material carrying the PBR base colour, alpha, emission, metallic and roughness."""
        pbr = material if isinstance(material, PBRMaterial) else material.to_pbr()
        if pbr is material:  # as in the GLB, an unset factor takes glTF's default
            metallic = 1.0 if pbr.metallicFactor is None else float(pbr.metallicFactor)
        else:  # MTL-style materials are dielectric
            metallic = 0.0
        roughness = 1.0 if pbr.roughnessFactor is None else float(pbr.roughnessFactor)
        base = [1.0] * 4
        if pbr.baseColorFactor is not None:
            base = trimesh.visual.color.to_float(pbr.baseColorFactor)
        emissive = [0.0] * 3 if pbr.emissiveFactor is None else np.asarray(pbr.emissiveFactor, float)
        uid = self.add("Material", material.name or "material", "", [
            Node("Version", [102]),
            Node("ShadingModel", ["phong"]),
            Node("MultiLayer", [0]),
            properties(
                ("DiffuseColor", "Color", "", "A", *map(float, base[:3])),
                ("DiffuseFactor", "Number", "", "A", 1.0),
                ("TransparencyFactor", "Number", "", "A", 1.0 - float(base[3])),
                ("Opacity", "double", "Number", "", float(base[3])),
                ("EmissiveColor", "Color", "", "A", *map(float, emissive[:3])),
                ("EmissiveFactor", "Number", "", "A", 1.0),
                ("ReflectionFactor", "Number", "", "A", metallic),
                # Blender reads roughness as 1 - sqrt(Shininess) / 10
                ("Shininess", "Number", "", "A", (10.0 * (1.0 - roughness)) ** 2),
            ),
        ])
        for attribute, slot in TEXTURE_SLOTS.items():
            image = getattr(pbr, attribute, None)
            if image is not None:
                self.connect(self.texture(image), uid, slot)
        return uid

    def texture(self, image: Image.Image) -> np.int64:
        """A Texture and its Video with the image file embedded (Content), made once per image."""
        key = image_key(image)
        if key not in self.textures:
            payload, mime_type = encode_image(image)
            filename = f"texture{len(self.textures)}.{'jpg' if mime_type == 'image/jpeg' else 'png'}"
            video = self.add("Video", filename, "Clip", [
                Node("Type", ["Clip"]),
                properties(("Path", "KString", "XRefUrl", "", filename)),
                Node("UseMWClipping", [0]),
                Node("Filename", [filename]),
                Node("RelativeFilename", [filename]),
                Node("Content", [payload]),
            ])
            texture = self.add("Texture", filename, "", [
                Node("Type", ["TextureVideoClip"]),
                Node("Version", [202]),
                Node("TextureName", [f"{filename}\x00\x01Texture"]),
                properties(),
                Node("Media", [f"{filename}\x00\x01Video"]),
                Node("FileName", [filename]),
                Node("RelativeFilename", [filename]),
            ])
            self.connect(video, texture)
            self.textures[key] = texture
        return self.textures[key]
