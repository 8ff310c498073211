"""Skinning quality and time of rigcli's bone heat prior, its learned refinement and Blender's bone heat.

    python benchmarks/skinning_quality.py [--data ../shared/data/rigged] [--every 1] [--refiner PATH]
                                          [--max-influences 4] [--bpy-python PYTHON] [--bone-heat-scale 1]
                                          [--json out.json]

For every NAME.obj + NAME_rig.txt in the folder (or every `--every`th by sorted name: `--every 14` on
../shared/data/train is the held-out check, rigs no constant was chosen on), each method's weights on the ground-truth skeleton are
scored against the artist's (precision/recall of influences > 1e-4, average L1 per vertex, deformation
error over 10 random poses in the unit cube): rigcli's bone heat prior (rigcli.skinning.heat), the
refiner's correction of it (rigcli.skinning.refine; the shipped one, or `--refiner` a checkpoint; 'none'
skips it) and Blender's Automatic Weights (bone heat, see bone_heat.py; its time is Blender's parenting alone).
rigcli's weights are scored as `rig` writes them: each vertex's `--max-influences` strongest, renormalized.
Every method runs in this one process. The summary gives ratios to the prior and on how many models each
method beats it, over all models and over one-part and multi-part meshes apart.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from bone_heat_runner import add_bone_heat_options, bone_heat, bpy_python
from rigcli.eval.skinning import Weights, deformation_error, skinning_metrics
from rigcli.export.formats import strongest
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import refiner_path
from rigcli.skinning.heat import skinning_prior
from rigcli.skinning.refine import load_refiner
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh, Skeleton

SHARED = Path(__file__).resolve().parents[1].parent / "shared"

# A method gives weights (V,J) for a mesh and its skeleton, and the seconds they took.
Method = Callable[[Mesh, Skeleton], tuple[np.ndarray, float]]

METRICS = ("precision", "recall", "avg_l1", "deformation", "seconds")

FOOTNOTE = (
    "Bone heat sees each mesh in its file's units (times --bone-heat-scale). Its unweighted vertices are scored\n"
    "as Blender leaves them: no influence at all (precision 0, recall 0, L1 1), and at rest when posed, as\n"
    "Blender's Armature modifier leaves a vertex no group holds (weight 1 on the root, which these poses never\n"
    "turn). Ratios are to the prior's mean."
)


def timed(weights_of: Callable[[Mesh, Skeleton], np.ndarray]) -> Method:
    def method(mesh: Mesh, skeleton: Skeleton) -> tuple[np.ndarray, float]:
        start = time.perf_counter()
        weights = weights_of(mesh, skeleton)
        return weights, time.perf_counter() - start
    return method


def written(weights: np.ndarray, influences: int) -> np.ndarray:
    """`weights` `(V,J)` as `rig` writes them: each vertex's `influences` strongest, renormalized."""
    return strongest(weights, influences).toarray()


def methods(python: str | None, scale: float, refiner: Path | None, influences: int) -> dict[str, Method]:
    """The prior always; the refiner given its checkpoint, both cut to `influences` a vertex; Blender's
    bone heat given a bpy Python (Blender seeing the mesh times `scale`)."""
    chosen = {"prior": timed(lambda mesh, skeleton: written(
        skinning_prior(mesh.vertices, mesh.faces, skeleton), influences))}
    if refiner is not None:
        model = load_refiner(refiner)
        chosen["refined"] = timed(lambda mesh, skeleton: written(model(mesh.vertices, mesh.faces, skeleton), influences))
    if python is not None:
        def blender(mesh: Mesh, skeleton: Skeleton) -> tuple[np.ndarray, float]:
            result = bone_heat(mesh.vertices, mesh.faces, skeleton, python, scale)
            return result.weights, result.seconds
        chosen["bone heat"] = blender
    return chosen


def scores(weights: np.ndarray, truth: Weights, skeleton: Skeleton, vertices: np.ndarray) -> dict[str, float]:
    """`skinning_metrics`, with unweighted vertices at rest when posed (see FOOTNOTE), and their count."""
    cube = UnitCube.fit(vertices)
    metrics = skinning_metrics(weights, truth, skeleton, vertices, cube)
    unweighted = weights.sum(axis=1) <= 0
    if unweighted.any():
        at_rest = weights.copy()
        at_rest[unweighted, skeleton.root] = 1.0
        metrics["deformation"] = deformation_error(
            at_rest, truth, cube.apply_skeleton(skeleton), cube.apply(vertices))
    return {**metrics, "unweighted": int(unweighted.sum())}


def evaluate(folder: Path, name: str, chosen: dict[str, Method]) -> dict:
    mesh = load_mesh(folder / f"{name}.obj")
    skeleton, truth = read_rignet(folder / f"{name}_rig.txt", len(mesh.vertices))
    row = {"vertices": len(mesh.vertices), "joints": len(skeleton), "parts": mesh.to_trimesh().body_count}
    for key, method in chosen.items():
        weights, seconds = method(mesh, skeleton)
        row[key] = {**scores(weights, truth, skeleton, mesh.vertices), "seconds": seconds}
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--every", type=int, default=1, help="only every Nth model by sorted name")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--refiner", default=str(refiner_path()), help="the refiner's checkpoint; 'none' skips it")
    parser.add_argument("--max-influences", type=int, default=4,
                        help="influences a vertex keeps, as `rig --max-influences` (a large one scores them all)")
    add_bone_heat_options(parser)
    args = parser.parse_args()
    refiner = None if args.refiner == "none" or not Path(args.refiner).is_file() else Path(args.refiner)
    chosen = methods(bpy_python(args.bpy_python), args.bone_heat_scale, refiner, args.max_influences)

    names = sorted(p.name[: -len("_rig.txt")] for p in args.data.glob("*_rig.txt"))[:: args.every]
    evaluate(args.data, names[0], chosen)  # first calls pay for lazy initialization (scipy, open3d): not timed
    rows = {name: evaluate(args.data, name, chosen) for name in names}
    # Per method, each model's count of vertices left with no weight.
    unweighted = {key: [row[key]["unweighted"] for row in rows.values()] for key in chosen}

    console = Console(width=140)
    for key in chosen:
        table = Table(title=f"{key} on {args.data}")
        for column in ("model", "V", "J", "parts", "prec%", "rec%", "L1", "deform", "s", "unweighted"):
            table.add_column(column, justify="left" if column == "model" else "right")
        for name, row in rows.items():
            table.add_row(name, str(row["vertices"]), str(row["joints"]), str(row["parts"]),
                          *formatted(row[key]), str(row[key]["unweighted"]))
        table.add_row("mean", "", "", "", *formatted(mean_of(rows.values(), key)), f"{np.mean(unweighted[key]):.1f}")
        console.print(table)

    groups = {"all": list(rows.values()), "one part": [row for row in rows.values() if row["parts"] == 1],
              "multi-part": [row for row in rows.values() if row["parts"] > 1]}
    for group, members in groups.items():
        if members:
            console.print(summary(f"{group}: mean over {len(members)} models, ground-truth skeletons", members, chosen))
    print(FOOTNOTE)
    if args.json:
        mean = {key: mean_of(rows.values(), key) for key in chosen}
        args.json.write_text(json.dumps({"models": rows, "mean": mean}, indent=1))


def mean_of(rows, key: str) -> dict[str, float]:
    """Method `key`'s mean of each metric over `rows`."""
    return {m: float(np.mean([row[key][m] for row in rows])) for m in METRICS}


def summary(title: str, rows: list[dict], chosen: dict[str, Method]) -> Table:
    """Each method's means over `rows`, their ratios to the prior's, and on how many of the models it
    beats the prior on L1, on deformation, and on both."""
    table = Table(title=title)
    for column in ("method", "prec%", "rec%", "L1", "deform", "s", "unweighted", "on models", "L1 / prior",
                   "deform / prior", "s / prior", "wins L1/deform/both"):
        table.add_column(column, justify="left" if column == "method" else "right")
    base = mean_of(rows, "prior")
    for key in chosen:
        m = mean_of(rows, key)
        unweighted = [row[key]["unweighted"] for row in rows]
        l1 = [row[key]["avg_l1"] < row["prior"]["avg_l1"] for row in rows]
        deform = [row[key]["deformation"] < row["prior"]["deformation"] for row in rows]
        wins = f"{sum(l1)}/{sum(deform)}/{sum(a and b for a, b in zip(l1, deform))}"
        table.add_row(key, *formatted(m), str(sum(unweighted)), str(np.count_nonzero(unweighted)),
                      f"{m['avg_l1'] / base['avg_l1']:.2f}", f"{m['deformation'] / base['deformation']:.2f}",
                      f"{m['seconds'] / base['seconds']:.2f}", "" if key == "prior" else wins)
    return table


def formatted(metrics: dict[str, float]) -> list[str]:
    """precision, recall, L1, deformation and seconds as the tables print them."""
    return [f"{metrics['precision']:.1f}", f"{metrics['recall']:.1f}", f"{metrics['avg_l1']:.3f}",
            f"{metrics['deformation']:.4f}", f"{metrics['seconds']:.2f}"]


if __name__ == "__main__":
    main()
