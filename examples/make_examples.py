"""Regenerate the shipped example: a procedural mannequin mesh and its skeleton.

    python examples/make_examples.py

Both files come from rigcli's own generator, so the example has no third-party assets.
"""

from pathlib import Path

import trimesh

from rigcli.data.synth.body import body_mesh
from rigcli.data.synth.humanoid import humanoid
from rigcli.io.rignet import write_rignet

HERE = Path(__file__).resolve().parent


def main() -> None:
    draft = humanoid(height=1.7)
    vertices, faces = body_mesh(draft.shapes, voxel=0.02, blend=draft.blend)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    # Marching cubes leaves a few vertices a hair apart: weld them and drop the slivers between,
    # or rounding them in the OBJ would leave the mesh with non-manifold edges.
    mesh.merge_vertices(digits_vertex=5)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    mesh.export(HERE / "mannequin.obj", digits=5)
    write_rignet(HERE / "mannequin_rig.txt", draft.skeleton)


if __name__ == "__main__":
    main()
