"""Skeleton generation: quality, time and memory of a trained model on every model of a folder.

    python benchmarks/skeleton.py [--model weights/skeleton_spatial.pt] [--data ../shared/data/rigged]

Per model: CD-J2J/J2B/B2B (x100, in the ground-truth mesh's unit cube) against its `_rig.txt`,
point (and prior) preparation, joint selection and encoder time, decoding speed in tokens per second, and the process's
peak resident memory at the end.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from rigcli.eval.skeleton import skeleton_metrics
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skeleton.frames import from_paper_frame
from rigcli.pipeline import SAMPLES
from rigcli.skeleton.generate import choose, draw, load_model, model_inputs, prior_input, weights_path
from rigcli.skeleton.select import WEIGHTS as SELECTOR
from rigcli.skeleton.select import installed_selector, selected

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=weights_path("spatial"))
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--samples", type=int, default=SAMPLES,
                        help="skeletons drawn side by side, the curve skeleton's joints they agree on kept; 1: greedy")
    parser.add_argument("--selector", type=Path, default=SELECTOR,
                        help="joint selector whose kept curve joints the draws vote on; a missing file: none")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    model, ordering = load_model(args.model)
    selector = installed_selector(args.selector)
    torch.set_grad_enabled(False)

    rows = {}
    for rig_path in sorted(args.data.glob("*_rig.txt")):
        name = rig_path.name[: -len("_rig.txt")]
        mesh = load_mesh(args.data / f"{name}.obj")
        truth, _ = read_rignet(rig_path)
        # The first attempt of `generate_skeleton`, stage by stage, so each stage can be timed.
        start = time.perf_counter()
        cloud, curve, cube = model_inputs(mesh, model)
        prepared = time.perf_counter()
        candidates = curve if selector is None else selected(selector, curve, cloud)
        chosen = time.perf_counter()
        prior = prior_input(model, curve)
        model.condition(torch.tensor(cloud, dtype=torch.float32)[None], None if prior is None else prior[None])
        encoded = time.perf_counter()
        sequences = draw(model, cloud, curve, args.samples, seed=0, greedy=args.samples == 1)
        decoded = time.perf_counter()
        skeleton = choose(sequences, ordering, cloud, curve, candidates)
        if skeleton is None:
            scores = {"cd_j2j": np.nan, "cd_j2b": np.nan, "cd_b2b": np.nan}
        else:
            skeleton = Skeleton(cube.invert(from_paper_frame(skeleton.joints)), skeleton.parents, skeleton.names)
            scores = skeleton_metrics(skeleton, truth, UnitCube.fit(mesh.vertices))
        rows[name] = {
            **scores,
            "joints": len(skeleton) if skeleton else 0,
            "true_joints": len(truth),
            "prepare_s": prepared - start,
            "select_s": chosen - prepared,
            "encoder_s": encoded - chosen,
            "tokens_per_s": sum(map(len, sequences)) / max(decoded - encoded, 1e-9),
            "total_s": time.perf_counter() - start,
        }

    voted_on = "the whole curve skeleton" if selector is None else args.selector.name
    table = Table(title=f"{args.model.name} ({ordering}), {args.samples} draws voting on {voted_on}, on {args.data}")
    columns = ["cd_j2j", "cd_j2b", "cd_b2b", "joints", "true_joints", "prepare_s", "select_s", "encoder_s", "tokens_per_s", "total_s"]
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
