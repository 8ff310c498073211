"""`rig-eval PRED GT` or `rig-eval --dataset GT_DIR --pred PRED_DIR`: score rigs against references."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import click
import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table

from rigcli.cli.common import run
from rigcli.errors import RigcliError
from rigcli.eval.skeleton import skeleton_metrics
from rigcli.eval.skinning import skinning_metrics
from rigcli.io.atomic import atomic_output, check_writable
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.normalize import UnitCube

log = logging.getLogger("rigcli")

RIG_SUFFIX = "_rig.txt"

# Score key -> (column title, number format), in table order.
COLUMNS = {
    "cd_j2j": ("CD-J2J", "{:.3f}"),
    "cd_j2b": ("CD-J2B", "{:.3f}"),
    "cd_b2b": ("CD-B2B", "{:.3f}"),
    "precision": ("Prec%", "{:.1f}"),
    "recall": ("Rec%", "{:.1f}"),
    "avg_l1": ("L1", "{:.3f}"),
    "deformation": ("Deform", "{:.4f}"),
}

FILE = click.Path(exists=True, dir_okay=False, path_type=Path)
FOLDER = click.Path(exists=True, file_okay=False, path_type=Path)


@click.command(name="rig-eval")
@click.argument("pred", required=False, type=FILE)
@click.argument("gt", required=False, type=FILE)
@click.option("--mesh", type=FILE, help="GT mesh to normalize by (default: NAME.obj beside NAME_rig.txt).")
@click.option("--dataset", "gt_dir", type=FOLDER, help="Folder of ground-truth NAME_rig.txt and NAME.obj.")
@click.option("--pred", "pred_dir", type=FOLDER, help="Folder of predicted NAME_rig.txt, with --dataset.")
@click.option("--json", "json_path", type=click.Path(path_type=Path), help="Also write the scores as JSON.")
def command(
    pred: Path | None,
    gt: Path | None,
    mesh: Path | None,
    gt_dir: Path | None,
    pred_dir: Path | None,
    json_path: Path | None,
) -> None:
    """Score predicted RigNet rig files against ground truth: skeleton Chamfer distances (x100, in the
    GT mesh's unit cube) and, when both share the GT skeleton, skinning precision, recall, L1 and
    deformation error."""
    if json_path is not None:
        check_writable(json_path)
    if pred and gt and not (gt_dir or pred_dir):
        pairs, missing = {model_name(gt): (pred, gt, mesh or mesh_beside(gt))}, []
    elif gt_dir and pred_dir and not (pred or gt or mesh):
        pairs, missing = pair_dataset(gt_dir, pred_dir)
    else:
        raise click.UsageError("give PRED GT [--mesh MESH], or --dataset GT_DIR --pred PRED_DIR")

    scores = {name: evaluate(*paths) for name, paths in pairs.items()}
    mean = mean_scores(list(scores.values()))
    Console().print(score_table(scores, mean))
    if json_path is not None:
        report = {"models": scores, "mean": mean, "missing": missing}
        with atomic_output(json_path) as temporary:
            temporary.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


def evaluate(pred_path: Path, gt_path: Path, mesh_path: Path | None) -> dict[str, float]:
    """Skeleton scores, and skinning scores when both files have weights on the same joints."""
    vertices = load_mesh(mesh_path).vertices if mesh_path is not None else None
    count = None if vertices is None else len(vertices)
    gt_skeleton, gt_weights = read_rignet(gt_path, count)
    pred_skeleton, pred_weights = read_rignet(pred_path, count)
    if vertices is None:
        log.warning("%s: no mesh; normalizing by the joints' bounding box, skinning not scored", gt_path)
        return skeleton_metrics(pred_skeleton, gt_skeleton, UnitCube.fit(gt_skeleton.joints))

    cube = UnitCube.fit(vertices)
    scores = skeleton_metrics(pred_skeleton, gt_skeleton, cube)
    if gt_weights is None:
        return scores
    if pred_weights is None:
        log.warning("%s has no skin lines: skinning not scored", pred_path)
    elif pred_skeleton.names != gt_skeleton.names:
        # Skinning is scored on the GT skeleton; weights on other joints have no column to compare with.
        log.warning("%s: skinning not scored, its joints are not those of %s", pred_path, gt_path)
    else:
        scores.update(skinning_metrics(pred_weights, gt_weights, gt_skeleton, vertices, cube))
    return scores


def pair_dataset(gt_dir: Path, pred_dir: Path) -> tuple[dict[str, tuple[Path, Path, Path | None]], list[str]]:
    """Models with a NAME_rig.txt in both folders, and the names of those lacking a prediction."""
    gt_names = {model_name(p) for p in gt_dir.glob(f"*{RIG_SUFFIX}")}
    pred_names = {model_name(p) for p in pred_dir.glob(f"*{RIG_SUFFIX}")}
    missing = sorted(gt_names - pred_names)
    if missing:
        log.warning("no prediction for %d of %d models: %s", len(missing), len(gt_names), ", ".join(missing))
    if pred_names - gt_names:
        log.warning("predictions without ground truth, ignored: %s", ", ".join(sorted(pred_names - gt_names)))
    if not gt_names & pred_names:
        raise RigcliError(f"no NAME{RIG_SUFFIX} is in both {gt_dir} and {pred_dir}")
    pairs = {}
    for name in sorted(gt_names & pred_names):
        gt = gt_dir / f"{name}{RIG_SUFFIX}"
        pairs[name] = (pred_dir / f"{name}{RIG_SUFFIX}", gt, mesh_beside(gt))
    return pairs, missing


def model_name(rig_path: Path) -> str:
    return rig_path.name.removesuffix(RIG_SUFFIX) if rig_path.name.endswith(RIG_SUFFIX) else rig_path.stem


def mesh_beside(rig_path: Path) -> Path | None:
    mesh = rig_path.with_name(f"{model_name(rig_path)}.obj")
    return mesh if mesh.is_file() else None


def mean_scores(scores: list[dict[str, float]]) -> dict[str, float]:
    """Each score's mean over the models that have it."""
    present = {key: [s[key] for s in scores if key in s] for key in COLUMNS}
    return {key: float(np.mean(values)) for key, values in present.items() if values}


def score_table(scores: dict[str, dict[str, float]], mean: dict[str, float]) -> Table:
    # Borders and padding cost columns that a plain 80-column pipe cannot spare.
    table = Table(
        box=box.SIMPLE_HEAD,
        show_edge=False,
        padding=0,
        caption="CD x100 in the ground-truth mesh's unit cube; Deform: mean offset over random poses",
    )
    table.add_column("model", no_wrap=True)
    for title, _ in COLUMNS.values():
        table.add_column(title, justify="right")
    for name, row in scores.items():
        table.add_row(name, *cells(row))
    table.add_section()
    table.add_row("mean", *cells(mean), style="bold")
    return table


def cells(row: dict[str, float]) -> list[str]:
    return [fmt.format(row[key]) if key in row else "-" for key, (_, fmt) in COLUMNS.items()]


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
