"""`python -m rigcli.data.synth --n 8 --out DIR`: write procedural rigged models as GLBs to look at.

The i-th model is of the i-th family in turn, so `--n 8` gives one of each. `--format obj` writes
NAME.obj and NAME_rig.txt instead, the layout `rig-eval` and the benchmarks read: with seeds far from
those a training build used (it takes 0, 1, 2, ...), that is a held-out synthetic test split.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import trimesh

from rigcli.data.synth.generate import FAMILIES, generate
from rigcli.export.glb import write_glb
from rigcli.io.rignet import write_rignet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=len(FAMILIES), help="how many models")
    parser.add_argument("--out", type=Path, required=True, help="folder to write NAME.glb into")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first model")
    parser.add_argument("--format", choices=("glb", "obj"), default="glb", help="GLB, or OBJ plus RigNet _rig.txt")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    families = list(FAMILIES)
    for i in range(args.n):
        sample = generate(args.seed + i, families[i % len(families)])
        rig = sample.rig
        path = args.out / f"{rig.mesh.name}.{args.format}"
        if args.format == "glb":
            write_glb(path, rig)
        else:
            trimesh.Trimesh(rig.mesh.vertices, rig.mesh.faces, process=False).export(path)
            write_rignet(args.out / f"{rig.mesh.name}_rig.txt", rig.skeleton, rig.weights)
        print(f"{path}: {len(sample.rig.skeleton)} joints, {len(sample.rig.mesh.vertices)} vertices")


if __name__ == "__main__":
    main()
