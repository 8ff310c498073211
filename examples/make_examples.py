"""Regenerate the shipped example: a procedural mannequin mesh and its skeleton.

    python examples/make_examples.py

Both files come from rigcli's own generator, so the example has no third-party assets.
"""

from pathlib import Path

import trimesh

from rigcli.data.synth.body import body_mesh, bone_capsules
from rigcli.data.synth.humanoid import humanoid
from rigcli.io.rignet import write_rignet

HERE = Path(__file__).resolve().parent


def main() -> None:
    skeleton, radius = humanoid(height=1.7)
    vertices, faces = body_mesh(bone_capsules(skeleton, radius), voxel=0.02, blend=0.02)
    trimesh.Trimesh(vertices, faces, process=False).export(HERE / "mannequin.obj", digits=5)
    write_rignet(HERE / "mannequin_rig.txt", skeleton)


if __name__ == "__main__":
    main()
