"""Skeleton generation: quality and time of `rig`'s skeleton on every model of a folder.

    python benchmarks/skeleton.py [--generator learned geometric] [--selector weights/selector.pt]
                                  [--ordering spatial] [--data ../shared/data/rigged] [--json out.json]
                                  [--held-out 20 --exclude-prefix mt_]

Per model and generator: CD-J2J/J2B/B2B (x100, in the ground-truth mesh's unit cube) against its
`_rig.txt` of the skeleton `rig` makes (`Rigger.skeleton`), its joint count, the distance from its
root to the artist's (`animator_root`: the pelvis or hips where the artist's root is a weightless
ground control), as a share of the bounding-box diagonal, and its time. The summary gives each
generator's means, how many models it beats the first generator on by CD-J2J, and how many roots
lie within 5% of the diagonal. `--held-out 20 --exclude-prefix mt_` on `../shared/data/train` scores
the artist rigs the models were not trained on.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from rigcli.choices import GENERATORS, ORDERINGS
from rigcli.data.dataset import is_held_out
from rigcli.eval.skeleton import animator_root, root_distance, skeleton_metrics
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import selector_path
from rigcli.pipeline import Rigger
from rigcli.preprocess.normalize import UnitCube

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
COLUMNS = ("cd_j2j", "cd_j2b", "cd_b2b", "joints", "root", "seconds")
ROOT_NEAR = 0.05


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generator", nargs="+", choices=GENERATORS, default=list(GENERATORS))
    parser.add_argument("--selector", type=Path, default=selector_path(), help="the learned generator's joint selector")
    parser.add_argument("--ordering", choices=ORDERINGS, default="spatial")
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--held-out", type=int, metavar="PERCENT", help="only the rigs training holds out at this percent")
    parser.add_argument("--exclude-prefix", nargs="+", default=[], help="leave out the models whose name starts so")
    args = parser.parse_args()

    rows: dict[str, dict[str, dict]] = {generator: {} for generator in args.generator}
    riggers = {g: Rigger(args.ordering, generator=g, selector_checkpoint=args.selector) for g in args.generator}
    true_joints = []
    for rig_path in sorted(args.data.glob("*_rig.txt")):
        name = rig_path.name[: -len("_rig.txt")]
        if name.startswith(tuple(args.exclude_prefix)) or (args.held_out is not None and not is_held_out(name, args.held_out)):
            continue
        mesh = load_mesh(args.data / f"{name}.obj")
        truth, weights = read_rignet(rig_path, len(mesh.vertices))
        true_joints.append(len(truth))
        truth_root = animator_root(truth, weights, mesh.vertices)
        for generator, rigger in riggers.items():
            start = time.perf_counter()
            skeleton = rigger.skeleton(mesh)
            seconds = time.perf_counter() - start
            rows[generator][name] = {**skeleton_metrics(skeleton, truth, UnitCube.fit(mesh.vertices)), "joints": len(skeleton),
                                     "root": root_distance(skeleton, truth, truth_root, mesh.vertices), "seconds": seconds}

    console = Console(width=160)
    first = args.generator[0]
    names = list(rows[first])
    table = Table(title=f"{args.data}: {', '.join(args.generator)} ({args.ordering}); artists' joints beside")
    table.add_column("model")
    for generator in args.generator:
        table.add_column(f"{generator} J2J / joints / root", justify="right")
    table.add_column("artist joints", justify="right")
    for name, count in zip(names, true_joints):
        table.add_row(name, *(f"{rows[g][name]['cd_j2j']:.2f} / {rows[g][name]['joints']} / {rows[g][name]['root']:.3f}" for g in args.generator), str(count))
    console.print(table)

    summary = Table(title=f"means over {len(names)} models (artists: {np.mean(true_joints):.1f} joints)")
    for column in ("generator", *COLUMNS, f"better than {first}", f"roots within {ROOT_NEAR:.0%}"):
        summary.add_column(column, justify="left" if column == "generator" else "right")
    means = {}
    for generator in args.generator:
        means[generator] = {c: float(np.mean([rows[generator][n][c] for n in names])) for c in COLUMNS}
        better = sum(rows[generator][n]["cd_j2j"] < rows[first][n]["cd_j2j"] for n in names)
        near = sum(rows[generator][n]["root"] <= ROOT_NEAR for n in names)
        summary.add_row(generator, *(f"{means[generator][c]:.3f}" if c == "root" else f"{means[generator][c]:.2f}" for c in COLUMNS),
                        "-" if generator == first else str(better), str(near))
    console.print(summary)
    if args.json:
        args.json.write_text(json.dumps({"models": rows, "mean": means, "true_joints": true_joints}, indent=1))


if __name__ == "__main__":
    main()
