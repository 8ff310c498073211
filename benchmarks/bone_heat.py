"""Blender's Automatic Weights (bone heat) for a mesh and its skeleton; runs under a Python with bpy.

    python benchmarks/bone_heat.py IN.npz OUT.npz

IN holds `vertices (V,3)`, `faces (F,3)`, `joints (J,3)` and `parents (J,)` (-1 for the root). The
armature has one bone per joint, from the joint to the mean of its children; a leaf's bone carries on
past it, away from its parent, by half their distance, as rigcli.skinning.heat's `bones`. So bone j moves
with joint j and its vertex group holds joint j's weights, RigNet's per-joint convention. OUT gets
`weights (V,J)` (rows normalized where non-zero), `unweighted` (how many vertices bone heat left with
no weight), and the `seconds` and peak `mib` of the parenting alone (see peak_memory.py).
benchmarks/bone_heat_runner.py runs it from rigcli's Python.
"""

import sys

import bpy
import numpy as np

from peak_memory import measured

# rigcli.skinning.heat.LEAF_EXTENSION (this Python has no rigcli).
LEAF_EXTENSION = 0.5

# A zero-length bone has no orientation: none is made shorter than this share of the mesh.
MIN_BONE = 1e-3


def bone_tails(joints: np.ndarray, parents: np.ndarray, extent: float) -> np.ndarray:
    """`(J,3)` the tail of each joint's bone, its head being the joint."""
    tails = np.empty_like(joints)
    for joint, head in enumerate(joints):
        children = np.flatnonzero(parents == joint)
        if len(children):
            tails[joint] = joints[children].mean(axis=0)
        else:  # a leaf (a lone root, with no parent, gets its own point: lengthened below)
            tails[joint] = head + LEAF_EXTENSION * (head - joints[max(parents[joint], 0)])
    bone = tails - joints
    length = np.linalg.norm(bone, axis=1, keepdims=True)
    # A bone with no direction (its children around its joint) points up: any direction is as good.
    direction = np.where(length > 0, bone / np.maximum(length, 1e-30), [0.0, 0.0, 1.0])
    return joints + direction * np.maximum(length, MIN_BONE * extent)


def bone_heat(vertices: np.ndarray, faces: np.ndarray, joints: np.ndarray, parents: np.ndarray) -> dict:
    """OUT's arrays (see above), from a fresh scene holding only this mesh and its armature."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mesh = bpy.data.meshes.new("mesh")
    mesh.from_pydata(vertices.tolist(), [], faces.tolist())
    body = bpy.data.objects.new("mesh", mesh)
    armature = bpy.data.objects.new("skeleton", bpy.data.armatures.new("skeleton"))
    scene.collection.objects.link(body)
    scene.collection.objects.link(armature)

    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode="EDIT")
    bones = [armature.data.edit_bones.new(str(joint)) for joint in range(len(joints))]
    extent = float(np.ptp(vertices, axis=0).max())
    for bone, head, tail, parent in zip(bones, joints, bone_tails(joints, parents, extent), parents):
        bone.head, bone.tail = head.tolist(), tail.tolist()
        if parent >= 0:
            bone.parent = bones[parent]
    bpy.ops.object.mode_set(mode="OBJECT")

    body.select_set(True)
    armature.select_set(True)
    _, seconds, mib = measured(lambda: bpy.ops.object.parent_set(type="ARMATURE_AUTO"))

    joint_of_group = {group.index: int(group.name) for group in body.vertex_groups}
    weights = np.zeros((len(vertices), len(joints)))
    for vertex in mesh.vertices:
        for membership in vertex.groups:
            weights[vertex.index, joint_of_group[membership.group]] = membership.weight
    total = weights.sum(axis=1, keepdims=True)
    weights = np.divide(weights, total, out=weights, where=total > 0)
    return {"weights": weights, "unweighted": int((total <= 0).sum()), "seconds": seconds, "mib": mib}


def main(source: str, target: str) -> None:
    data = np.load(source)
    np.savez(target, **bone_heat(data["vertices"], data["faces"], data["joints"], data["parents"]))


if __name__ == "__main__":
    main(*sys.argv[1:3])
