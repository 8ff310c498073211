"""Skeleton quality of the template-free geometric baseline, the bar a learned skeleton must clear.

    python benchmarks/skeleton_baselines.py [--data ../shared/data/rigged] [--limit N] [--json out.json]

For every NAME.obj + NAME_rig.txt in the folder: the curve skeleton of the voxelized solid
(`rigcli.skeleton.geometric`) scored against the artist's skeleton by CD-J2J, CD-J2B and CD-B2B (x100
in the unit cube of the mesh), with joint counts and seconds per model; and, as the floor any
skeleton must clear, a chain of `LINE_JOINTS` joints straight up through the mesh's centroid, which
knows nothing of the shape but its height. CD-J2J falls as joints are added along the same bones, so
the baseline is also scored with every bone halved (a joint at its midpoint): a skeleton is only
better than the baseline at a like joint count. Literature on ModelsResource,
CD-J2J: a geometric heuristic 4.7, Pinocchio 6.85, RigNet 4.14, MagicArticulate 3.34. Tune on
data/train; data/rigged is the test set.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from rigcli.eval.skeleton import skeleton_metrics
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton, default_names
from rigcli.skeleton.geometric import RESOLUTION, geometric_skeleton

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
METRICS = ("cd_j2j", "cd_j2b", "cd_b2b")
LINE_JOINTS = 15  # a joint count near the artists' on data/rigged


def model_names(folder: Path, limit: int | None) -> list[str]:
    """The folder's rigged models, or `limit` of them spread evenly over its (source-sorted) names."""
    names = sorted(p.name[: -len("_rig.txt")] for p in folder.glob("*_rig.txt"))
    if limit is not None and limit < len(names):
        names = [names[i] for i in np.linspace(0, len(names) - 1, limit).round().astype(int)]
    return names


def evaluate(folder: Path, name: str, resolution: int) -> dict:
    mesh = load_mesh(folder / f"{name}.obj")
    truth, _ = read_rignet(folder / f"{name}_rig.txt")
    start = time.perf_counter()
    predicted = geometric_skeleton(mesh.vertices, mesh.faces, resolution)
    seconds = time.perf_counter() - start
    cube = UnitCube.fit(mesh.vertices)
    line = {f"line_{key}": value for key, value in skeleton_metrics(centre_line(mesh.vertices), truth, cube).items()}
    halved = halved_bones(predicted)
    return {"joints": len(predicted), "truth_joints": len(truth), "seconds": seconds,
            **skeleton_metrics(predicted, truth, cube), **line,
            "halved_joints": len(halved), "halved_cd_j2j": skeleton_metrics(halved, truth, cube)["cd_j2j"]}


def halved_bones(skeleton: Skeleton) -> Skeleton:
    """The skeleton with a joint added at the middle of every bone: the same bones, twice the joints."""
    joints, parents = list(skeleton.joints), list(skeleton.parents)
    for child, parent in enumerate(skeleton.parents):
        if parent >= 0:
            joints.append((skeleton.joints[child] + skeleton.joints[parent]) / 2)
            parents.append(parent)
            parents[child] = len(joints) - 1
    return Skeleton(np.array(joints), np.array(parents), default_names(len(joints)))


def centre_line(vertices: np.ndarray) -> Skeleton:
    """A chain of `LINE_JOINTS` joints from the bottom to the top of the mesh (Y up) through its centroid."""
    joints = np.tile(vertices.mean(axis=0), (LINE_JOINTS, 1))
    joints[:, 1] = np.linspace(vertices[:, 1].min(), vertices[:, 1].max(), LINE_JOINTS)
    return Skeleton(joints, np.arange(LINE_JOINTS) - 1, [f"line_{i}" for i in range(LINE_JOINTS)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--limit", type=int, help="evaluate this many models, spread over the folder")
    parser.add_argument("--resolution", type=int, default=RESOLUTION)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    rows = {name: evaluate(args.data, name, args.resolution) for name in model_names(args.data, args.limit)}
    columns = ("joints", "truth_joints", "halved_joints", "seconds", *METRICS, "halved_cd_j2j",
               *(f"line_{key}" for key in METRICS))
    mean = {key: float(np.mean([row[key] for row in rows.values()])) for key in columns}

    table = Table(title=f"geometric skeleton baseline (resolution {args.resolution}) and the centre line "
                        f"({LINE_JOINTS} joints), on {args.data}")
    for column in ("model", "J", "GT J", "halved J", "s", "CD-J2J", "CD-J2B", "CD-B2B", "halved J2J",
                   "line J2J", "line J2B", "line B2B"):
        table.add_column(column, justify="left" if column == "model" else "right")
    for name, row in [*rows.items(), ("mean", mean)]:
        table.add_row(name, *(f"{row[key]:.0f}" for key in columns[:3]), *(f"{row[key]:.2f}" for key in columns[3:]))
    Console(width=160).print(table)
    if args.json:
        args.json.write_text(json.dumps({"resolution": args.resolution, "models": rows, "mean": mean}, indent=1))


if __name__ == "__main__":
    main()
