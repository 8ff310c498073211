"""Up-axis detection: does `--up auto` find which way up each model came, and what does a miss cost?

    python benchmarks/orientation.py [--data ../shared/data/rigged] [--model weights/up.pt] [--quality]
                                     [--held-out 10 --exclude-prefix mt_]

Every model (all Y up) is turned to each of the six up axes, and once more lying on its side after a
random turn about its own vertical (its facing changes, so its rig may too). Prints the scorer's
accuracy per axis, its misses, what `rig` does with its guesses at several confidence thresholds (the
file's Y up kept below), and its time a mesh. With `--quality` it also rigs: where the axis is
found, the turned-back mesh is the upright one bit for bit (checked), so its rig is the upright rig;
the misses and the side-lying turns are rigged again, and CD-J2J (default skeleton) and skinning L1
(the artist's skeleton, the default skinning) are compared with the upright figures.
`--data ../shared/data/train --held-out 10 --exclude-prefix mt_` scores the artist rigs the scorer's
training holds out.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.spatial.transform import Rotation

from rigcli.data.dataset import is_held_out
from rigcli.eval.skeleton import skeleton_metrics
from rigcli.eval.skinning import average_l1
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.pipeline import Rigger
from rigcli.preprocess.normalize import UnitCube
from rigcli.models import up_path
from rigcli.preprocess.orient import UP_AXES, up_turn
from rigcli.preprocess.up_scorer import detect_up, load_up_scorer
from rigcli.rig import Mesh, Skeleton

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SIDES = ("x", "-x", "z", "-z")


def laid(mesh: Mesh, axis: str, facing: float = 0.0) -> tuple[Mesh, np.ndarray]:
    """An upright mesh turned `facing` degrees about its vertical, then laid with its up on `axis`;
    and the rotation that did it."""
    rotation = up_turn(axis).T @ Rotation.from_euler("y", facing, degrees=True).as_matrix()
    return mesh.rotated(rotation), rotation


def rig_scores(rigger: Rigger, mesh: Mesh, rotation: np.ndarray, truth: Skeleton, truth_weights: np.ndarray,
               cube: UnitCube) -> tuple[float, float]:
    """CD-J2J of the default skeleton and L1 of the default skinning on the artist's skeleton, for a
    mesh that is the upright one turned by `rotation`; scored in the upright frame."""
    skeleton = rigger.skeleton(mesh).rotated(rotation.T)
    j2j = skeleton_metrics(skeleton, truth, cube)["cd_j2j"]
    return j2j, average_l1(rigger.weights(mesh, truth.rotated(rotation)), truth_weights)


def group(case: str) -> str:
    return "upright" if case == "y" else "side" if case == "side" else "laid"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--model", type=Path, default=up_path())
    parser.add_argument("--quality", action="store_true", help="also rig the misses and the side-lying turns")
    parser.add_argument("--held-out", type=int, metavar="PERCENT", help="only the rigs training holds out at this percent")
    parser.add_argument("--exclude-prefix", nargs="+", default=[], help="leave out the models whose name starts so")
    args = parser.parse_args()
    scorer = load_up_scorer(args.model)
    rigger = Rigger()
    rng = np.random.default_rng(0)
    cases = (*UP_AXES, "side")
    found = {case: [] for case in cases}
    scores = {case: [] for case in ("upright", *cases)}
    misses, seconds, verdicts = [], [], []
    for rig_path in sorted(args.data.glob("*_rig.txt")):
        name = rig_path.name[: -len("_rig.txt")]
        if name.startswith(tuple(args.exclude_prefix)) or (args.held_out is not None and not is_held_out(name, args.held_out)):
            continue
        upright = load_mesh(args.data / f"{name}.obj")
        truth, truth_weights = read_rignet(rig_path, len(upright.vertices))
        cube = UnitCube.fit(upright.vertices)
        if args.quality:
            scores["upright"].append(rig_scores(rigger, upright, np.eye(3), truth, truth_weights, cube))
        side = str(rng.choice(SIDES))
        for case in cases:
            axis = side if case == "side" else case
            mesh, rotation = laid(upright, axis, rng.uniform(0, 360) if case == "side" else 0.0)
            start = time.perf_counter()
            guess, confidence = detect_up(scorer, mesh.vertices, mesh.faces)
            seconds.append(time.perf_counter() - start)
            found[case].append(guess == axis)
            verdicts.append((case, axis, guess, confidence))
            if guess != axis:
                misses.append(f"{name} laid {case} (up {axis}): guessed {guess} at {confidence:.2f}")
            back, rotation = mesh.rotated(up_turn(guess)), up_turn(guess) @ rotation
            if guess == axis and case != "side":
                assert np.array_equal(back.vertices, upright.vertices), name
                if args.quality:
                    scores[case].append(scores["upright"][-1])
            elif args.quality:
                scores[case].append(rig_scores(rigger, back, rotation, truth, truth_weights, cube))

    console = Console()
    table = Table(title=f"up axis found, {len(found['y'])} models")
    for case in cases:
        table.add_column(case, justify="right")
    table.add_column("all six", justify="right")
    table.add_row(*(f"{np.mean(found[case]):.0%}" for case in cases),
                  f"{np.mean([x for case in UP_AXES for x in found[case]]):.1%}")
    console.print(table)
    for miss in misses:
        console.print(f"miss: {miss}")
    table = Table(title=f"--up auto: Y up kept below a threshold (the shipped one, {scorer.config.threshold:.2f}: *)")
    for column in ("threshold", "upright kept", "laid found", "all six", "side"):
        table.add_column(column, justify="right")
    for threshold in sorted({0.0, 0.5, 0.8, 0.9, 0.95, 0.99, scorer.config.threshold}):
        chosen = [(case, axis, guess if confidence >= threshold else "y") for case, axis, guess, confidence in verdicts]
        right = {key: [g == a for c, a, g in chosen if group(c) == key] for key in ("upright", "laid", "side")}
        six = [g == a for c, a, g in chosen if c != "side"]
        table.add_row(f"{threshold:.2f}" + "*" * (threshold == scorer.config.threshold), *(f"{np.mean(right[key]):.1%}" for key in ("upright", "laid")),
                      f"{np.mean(six):.1%}", f"{np.mean(right['side']):.1%}")
    console.print(table)
    console.print(f"time a mesh: median {1000 * np.median(seconds):.0f} ms, slowest {1000 * max(seconds):.0f} ms")
    if args.quality:
        table = Table(title="mean figures, the mesh rigged as --up auto turns it")
        for column in ("case", "CD-J2J", "skinning L1"):
            table.add_column(column, justify="right")
        for case, rows in scores.items():
            j2j, l1 = np.mean(rows, axis=0)
            table.add_row(case, f"{j2j:.2f}", f"{l1:.3f}")
        console.print(table)


if __name__ == "__main__":
    main()
