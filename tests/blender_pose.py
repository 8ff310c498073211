"""Import a rigged GLB or FBX into an empty Blender scene, pose bones, save the deformed vertices.

Runs under rigcheck's Python (bpy 5.0.1); tests/test_fbx.py calls it:

    python blender_pose.py MODEL POSES.json OUT.npy

POSES.json lists `[bone name, 4x4 world-space delta]`, parents before children; each bone is moved to
`delta @ its rest matrix`, so the pose does not depend on how the importer oriented the bones.
Or it is `{"frame": F}`: the file's own animation is imported and played to frame F (time 0 at frame 0).
OUT.npy gets the skinned mesh's evaluated vertices in Blender's world frame, in the file's vertex order.
"""

import json
import sys

import bpy
import numpy as np
from mathutils import Matrix


def main(model: str, poses: str, out: str) -> None:
    spec = json.load(open(poses))
    animated = isinstance(spec, dict)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if model.lower().endswith(".fbx"):
        bpy.ops.import_scene.fbx(filepath=model, use_anim=animated, anim_offset=0.0)
    else:
        bpy.ops.import_scene.gltf(filepath=model)
    # the skinned mesh (the glTF importer also adds an unlinked bone-shape mesh)
    (mesh,) = [o for o in bpy.context.scene.objects if any(m.type == "ARMATURE" for m in o.modifiers)]
    (armature,) = [m.object for m in mesh.modifiers if m.type == "ARMATURE"]
    if animated:
        bpy.context.scene.frame_set(spec["frame"])
    else:
        to_world = np.array(armature.matrix_world)
        rest = {bone.name: np.array(bone.matrix) for bone in armature.pose.bones}
        for name, delta in spec:
            target = np.linalg.inv(to_world) @ np.array(delta) @ to_world @ rest[name]
            armature.pose.bones[name].matrix = Matrix(target.tolist())
            bpy.context.view_layer.update()
    evaluated = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    data = evaluated.to_mesh()
    points = np.zeros(len(data.vertices) * 3)
    data.vertices.foreach_get("co", points)
    world = np.array(evaluated.matrix_world)
    np.save(out, points.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3])
    evaluated.to_mesh_clear()


if __name__ == "__main__":
    main(*sys.argv[1:4])
