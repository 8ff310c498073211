"""Skeleton generation: quality, time and memory of a trained model on every model of a folder.

    python benchmarks/skeleton.py [--model weights/skeleton_spatial.pt] [--data ../shared/data/rigged]

Per model: CD-J2J/J2B/B2B (x100, in the ground-truth mesh's unit cube) against its `_rig.txt` of
the skeleton `rig` makes (`Rigger.skeleton`), its time, and the process's peak resident memory at the end.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from rigcli.errors import RigcliError
from rigcli.eval.skeleton import skeleton_metrics
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import selector_path, skeleton_path
from rigcli.pipeline import DRAWS, Rigger
from rigcli.preprocess.normalize import UnitCube

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=skeleton_path("spatial"))
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--samples", type=int, default=DRAWS,
                        help="skeletons drawn side by side, the curve skeleton's joints they agree on kept; 1: greedy")
    parser.add_argument("--selector", type=Path, default=selector_path(),
                        help="joint selector whose kept curve joints the draws vote on; a missing file: none")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rigger = Rigger(draws=args.samples, skeleton_checkpoint=args.model, selector_checkpoint=args.selector)
    ordering = rigger.skeleton_model[1]
    rows = {}
    for rig_path in sorted(args.data.glob("*_rig.txt")):
        name = rig_path.name[: -len("_rig.txt")]
        mesh = load_mesh(args.data / f"{name}.obj")
        truth, _ = read_rignet(rig_path)
        start = time.perf_counter()
        try:
            skeleton = rigger.skeleton(mesh)
        except RigcliError:
            skeleton = None
        seconds = time.perf_counter() - start
        if skeleton is None:
            scores = {"cd_j2j": np.nan, "cd_j2b": np.nan, "cd_b2b": np.nan}
        else:
            scores = skeleton_metrics(skeleton, truth, UnitCube.fit(mesh.vertices))
        rows[name] = {**scores, "joints": len(skeleton) if skeleton else 0, "true_joints": len(truth), "total_s": seconds}

    voted_on = "the whole curve skeleton" if rigger.joint_selector is None else args.selector.name
    table = Table(title=f"{args.model.name} ({ordering}), {args.samples} draws voting on {voted_on}, on {args.data}")
    columns = ["cd_j2j", "cd_j2b", "cd_b2b", "joints", "true_joints", "total_s"]
    table.add_column("model")
    for column in columns:
        table.add_column(column, justify="right")
    for name, row in rows.items():
        table.add_row(name, *(f"{row[c]:.2f}" if isinstance(row[c], float) else str(row[c]) for c in columns))
    mean = {c: float(np.nanmean([r[c] for r in rows.values()])) for c in columns}
    table.add_row("mean", *(f"{mean[c]:.2f}" for c in columns))
    Console(width=160).print(table)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory {peak:.0f} MiB; {sum(np.isnan(r['cd_j2j']) for r in rows.values())} failures")
    if args.json:
        args.json.write_text(json.dumps({"models": rows, "mean": mean, "peak_mib": peak}, indent=1))


if __name__ == "__main__":
    main()
