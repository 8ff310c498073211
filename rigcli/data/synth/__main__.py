"""`python -m rigcli.data.synth --n 8 --out DIR`: write procedural rigged models as GLBs to look at.

The i-th model is of the i-th family in turn, so `--n 8` gives one of each.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rigcli.data.synth.generate import FAMILIES, generate
from rigcli.export.glb import write_glb


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=len(FAMILIES), help="how many models")
    parser.add_argument("--out", type=Path, required=True, help="folder to write NAME.glb into")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first model")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    families = list(FAMILIES)
    for i in range(args.n):
        sample = generate(args.seed + i, families[i % len(families)])
        path = args.out / f"{sample.rig.mesh.name}.glb"
        write_glb(path, sample.rig)
        print(f"{path}: {len(sample.rig.skeleton)} joints, {len(sample.rig.mesh.vertices)} vertices")


if __name__ == "__main__":
    main()
