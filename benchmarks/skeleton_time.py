"""Time to a skeleton for one mesh decimated to 20k faces, each way `rig` makes one.

    python benchmarks/skeleton_time.py [--mesh ../shared/data/unrigged/magicarticulate_boy.obj] [--faces 20000]

The issue's target: a 20k-face mesh gets its skeleton in under 5 s on this machine. Rows: both
orderings with `rig`'s 8 draws and greedy (`--samples 1`), and the geometric baseline
(`--generator geometric`), whose time is the ratio's denominator. Each is the skeleton stage alone
(`Rigger.skeleton`: points, curve skeleton, the joint selector when installed, encoder,
decoding, the vote), best of `preprocess.py`'s REPEATS runs, models loaded beforehand, for each of
`--seeds` seeds: the time depends on the draws, since decoding lasts until the longest of them ends.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from preprocess import REPEATS, SHARED, best_time, with_face_count
from rigcli.io.mesh import load_mesh
from rigcli.pipeline import Rigger
from rigcli.rig import Mesh
from rigcli.skeleton.geometric import geometric_skeleton


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=SHARED / "data" / "unrigged" / "magicarticulate_boy.obj")
    parser.add_argument("--faces", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, default=6)
    args = parser.parse_args()
    vertices, faces = with_face_count(load_mesh(args.mesh), args.faces)
    mesh = Mesh.from_arrays(vertices, faces)

    baseline, skeleton = best_time(geometric_skeleton, vertices, faces)
    rows = [("geometric baseline", "-", [baseline], len(skeleton))]
    for ordering in ("spatial", "hier"):
        for draws in (8, 1):
            rigger = Rigger(ordering, draws=draws)
            runs = []
            for seed in range(args.seeds):
                rigger.seed = seed  # the models stay loaded
                runs.append(best_time(rigger.skeleton, mesh))
            rows.append((f"transformer, {ordering}", str(draws), [seconds for seconds, _ in runs], len(runs[0][1])))

    table = Table(title=f"{args.mesh.name} at {len(faces)} faces, best of {REPEATS}, seeds 0-{args.seeds - 1}")
    for column in ("skeleton", "draws", "median s", "slowest s", "× baseline", "joints (seed 0)"):
        table.add_column(column, justify="left" if column == "skeleton" else "right")
    for name, samples, seconds, joints in rows:
        median = float(np.median(seconds))
        table.add_row(name, samples, f"{median:.2f}", f"{max(seconds):.2f}", f"{median / baseline:.1f}", str(joints))
    Console(width=100).print(table)


if __name__ == "__main__":
    main()
