"""Skinning quality and time of the volumetric geodesic prior with each model's own skeleton.

    python benchmarks/prior_quality.py [--data ../shared/data/rigged] [--json out.json]

For every NAME.obj + NAME_rig.txt in the folder: the prior's weights on the ground-truth skeleton
scored against the artist's weights (precision/recall of influences > 1e-4, average L1 per vertex,
deformation error over 10 random poses in the unit cube), next to the cheapest baseline run in the
same process (the same bones and falloff over straight-line distances).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from rigcli.eval.skinning import skinning_metrics
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skinning.geodesic import geodesic_prior, owned_segments, segment_distances, weights_from_distances

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def straight_line_prior(vertices: np.ndarray, skeleton: Skeleton, cube: UnitCube) -> np.ndarray:
    """The same bones and falloff as the prior, with straight-line distances: what the volume adds."""
    unit = cube.apply_skeleton(skeleton)
    distances = segment_distances(cube.apply(vertices), *owned_segments(unit.joints, unit.parents))
    return weights_from_distances(distances)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    rows = {}
    for rig_path in sorted(args.data.glob("*_rig.txt")):
        name = rig_path.name[: -len("_rig.txt")]
        mesh = load_mesh(args.data / f"{name}.obj")
        skeleton, truth = read_rignet(rig_path, len(mesh.vertices))
        cube = UnitCube.fit(mesh.vertices)
        start = time.perf_counter()
        prior = geodesic_prior(mesh.vertices, mesh.faces, skeleton)
        seconds = time.perf_counter() - start
        rows[name] = {
            "vertices": len(mesh.vertices),
            "joints": len(skeleton),
            "seconds": seconds,
            "prior": skinning_metrics(prior, truth, skeleton, mesh.vertices, cube),
            "straight_line": skinning_metrics(straight_line_prior(mesh.vertices, skeleton, cube), truth, skeleton,
                                              mesh.vertices, cube),
        }

    table = Table(title=f"geodesic prior vs straight-line prior (SL) on {args.data}")
    for column in ("model", "V", "J", "s", "prec%", "rec%", "L1", "deform", "SL L1", "SL deform"):
        table.add_column(column, justify="left" if column == "model" else "right")
    for name, row in rows.items():
        p, n = row["prior"], row["straight_line"]
        table.add_row(name, str(row["vertices"]), str(row["joints"]), f"{row['seconds']:.2f}",
                      f"{p['precision']:.1f}", f"{p['recall']:.1f}", f"{p['avg_l1']:.3f}",
                      f"{p['deformation']:.4f}", f"{n['avg_l1']:.3f}", f"{n['deformation']:.4f}")
    mean = {key: {m: float(np.mean([r[key][m] for r in rows.values()])) for m in rows[next(iter(rows))][key]}
            for key in ("prior", "straight_line")}
    seconds = float(np.mean([r["seconds"] for r in rows.values()]))
    p, n = mean["prior"], mean["straight_line"]
    table.add_row("mean", "", "", f"{seconds:.2f}", f"{p['precision']:.1f}", f"{p['recall']:.1f}",
                  f"{p['avg_l1']:.3f}", f"{p['deformation']:.4f}", f"{n['avg_l1']:.3f}", f"{n['deformation']:.4f}")
    Console(width=140).print(table)
    print(f"L1 ratio geodesic / straight line: {p['avg_l1'] / n['avg_l1']:.2f}; "
          f"deformation ratio: {p['deformation'] / n['deformation']:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"models": rows, "mean": mean, "mean_seconds": seconds}, indent=1))


if __name__ == "__main__":
    main()
