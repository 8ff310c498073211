"""Time to a skeleton for one mesh decimated to 20k faces, each way `rig` makes one.

    python benchmarks/skeleton_time.py [--mesh ../shared/data/unrigged/magicarticulate_boy.obj] [--faces 20000]

The target: a 20k-face mesh gets its skeleton in 1.5 s on this machine. Rows: the geometric baseline
(`--generator geometric`: the curve skeleton alone), whose time is the ratio's denominator, and the
learned generator (the curve skeleton, the surface sample, the joint selector) in both orderings.
Each is the skeleton stage alone (`Rigger.skeleton`), best of `preprocess.py`'s REPEATS runs, the
model loaded beforehand, for each of `--seeds` seeds of the surface sample.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=SHARED / "data" / "unrigged" / "magicarticulate_boy.obj")
    parser.add_argument("--faces", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    vertices, faces = with_face_count(load_mesh(args.mesh), args.faces)
    mesh = Mesh.from_arrays(vertices, faces)

    rows = []
    for generator, ordering in (("geometric", "spatial"), ("learned", "spatial"), ("learned", "hier")):
        rigger = Rigger(ordering, generator=generator)
        if generator == "learned":
            rigger.joint_selector  # loaded before the clock starts
        runs = []
        for seed in range(args.seeds):
            rigger.seed = seed
            runs.append(best_time(rigger.skeleton, mesh))
        rows.append((f"{generator}, {ordering}", [seconds for seconds, _ in runs], len(runs[0][1])))

    baseline = float(np.median(rows[0][1]))
    table = Table(title=f"{args.mesh.name} at {len(faces)} faces, best of {REPEATS}, seeds 0-{args.seeds - 1}")
    for column in ("skeleton", "median s", "slowest s", "× baseline", "joints (seed 0)"):
        table.add_column(column, justify="left" if column == "skeleton" else "right")
    for name, seconds, joints in rows:
        median = float(np.median(seconds))
        table.add_row(name, f"{median:.2f}", f"{max(seconds):.2f}", f"{median / baseline:.1f}", str(joints))
    Console(width=100).print(table)


if __name__ == "__main__":
    main()
