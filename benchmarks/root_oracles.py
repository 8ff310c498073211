"""Root oracles: how near the animator's root the best candidate of each set lies, per model of a folder.

    python benchmarks/root_oracles.py [--data ../shared/data/rigged] [--held-out 20 --exclude-prefix mt_]

A root finder that places its root at one of a set of candidates can do no better than the set's
nearest candidate. The sets: the curve skeleton's joints, any point on its bones, the interior
voxel centres of the solid it is thinned from, and the mesh's vertices; and the curve joints with
a free offset of at most r (the nearest joint within 5% + r). Distances are shares of the mesh's
bounding-box diagonal to `animator_root`, as `benchmarks/skeleton.py` scores the root.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rigcli.data.dataset import is_held_out
from rigcli.eval.skeleton import animator_root
from rigcli.geometry import nearest_segments
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.prepared import Prepared
from rigcli.skeleton.geometric import RESOLUTION, geometric_skeleton

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
NEAR = 0.05
SETS = ("curve joint", "curve bone", "voxel centre", "vertex")
REACHES = (0.05, 0.1, 0.15)


def nearest_candidates(name: str, folder: Path) -> np.ndarray:
    """`(len(SETS),)` the distance from the animator's root of the rig `name` to each set's nearest candidate."""
    mesh = load_mesh(folder / f"{name}.obj")
    truth, weights = read_rignet(folder / f"{name}_rig.txt", len(mesh.vertices))
    target = truth.joints[animator_root(truth, weights, mesh.vertices)]
    prepared = Prepared(mesh)
    occupancy, origin, pitch = prepared.solid(RESOLUTION)
    curve = geometric_skeleton(prepared.mesh.vertices, prepared.mesh.faces, solid=(occupancy, origin, pitch))
    joint = np.linalg.norm(curve.joints - target, axis=1).min()
    bone = nearest_segments(target[None], curve.joints[curve.bones])[2][0] if len(curve.bones) else joint
    voxel = np.linalg.norm(origin + pitch * np.argwhere(occupancy) - target, axis=1).min()
    vertex = np.linalg.norm(mesh.vertices - target, axis=1).min()
    return np.array([joint, bone, voxel, vertex]) / np.linalg.norm(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--held-out", type=int, metavar="PERCENT", help="only the rigs training holds out at this percent")
    parser.add_argument("--exclude-prefix", nargs="+", default=[], help="leave out the models whose name starts so")
    args = parser.parse_args()

    names = [path.name[: -len("_rig.txt")] for path in sorted(args.data.glob("*_rig.txt"))]
    names = [name for name in names if not name.startswith(tuple(args.exclude_prefix))
             and (args.held_out is None or is_held_out(name, args.held_out))]
    distances = []
    for name in names:
        distances.append(nearest_candidates(name, args.data))
        print(name.ljust(40), "  ".join(f"{s} {d:.3f}" for s, d in zip(SETS, distances[-1])), flush=True)
    distances = np.array(distances)
    print(f"\n{len(names)} models, nearest candidate within {NEAR:.0%} of the diagonal (mean distance):")
    for column, name in enumerate(SETS):
        print(f"  {name}: {int((distances[:, column] <= NEAR).sum())} ({distances[:, column].mean():.3f})")
    for reach in REACHES:
        print(f"  curve joint + an offset of at most {reach}: {int((distances[:, 0] <= NEAR + reach).sum())}")


if __name__ == "__main__":
    main()
