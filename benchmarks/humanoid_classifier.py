"""Humanoid or not: how `rig --template auto` decides, on every model of some folders.

    python benchmarks/humanoid_classifier.py [--data ../shared/data/rigged DIR ...] [--up y auto]
                                             [--held-out 20 --exclude-prefix mt_]

A model is a humanoid where its folder's MANIFEST.tsv files it in the category humanoid, or, in a
folder without one (`python -m rigcli.data.synth --format obj`), where its name starts "humanoid_".
Per `--up` setting (as `rig --up` turns the mesh first) the landmark finder's likelihood, averaged
over its turns as `rig` reads it; the table lists every model it gets wrong and counts the rest.
"humanoid-named" says where the artist's own skeleton carries a humanoid's joint names anyway.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from rich.console import Console
from rich.table import Table

from rigcli.data.dataset import is_held_out
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.pipeline import Rigger
from rigcli.preprocess.prepared import Prepared
from rigcli.skeleton.train_landmarks import landmark_joints

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def categories(folder: Path) -> dict[str, bool]:
    """Model name -> whether it is a humanoid, for every OBJ of `folder` with a `_rig.txt`."""
    names = sorted(path.stem for path in folder.glob("*.obj") if (folder / f"{path.stem}_rig.txt").is_file())
    if (folder / "MANIFEST.tsv").is_file():
        with open(folder / "MANIFEST.tsv", newline="") as manifest:
            rows = {row["name"]: row["category"] for row in csv.DictReader(manifest, delimiter="\t")}
        return {name: rows.get(name) == "humanoid" for name in names}
    return {name: name.startswith("humanoid_") for name in names}


def likelihood(rigger: Rigger, path: Path) -> float:
    """How likely `rig --template auto` with `rigger`'s up setting takes the mesh at `path` for a
    humanoid, turned as `rig` turns it (`Rigger.upright`, the humanoid's standing included)."""
    return rigger.humanoid_likelihood(Prepared(rigger.upright(load_mesh(path), path)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", default=[SHARED / "data" / "rigged"])
    parser.add_argument("--up", nargs="+", default=["y", "auto"], help="the `rig --up` settings to compare")
    parser.add_argument("--held-out", type=int, metavar="PERCENT", help="only the rigs training holds out at this percent")
    parser.add_argument("--exclude-prefix", nargs="+", default=[], help="leave out the models whose name starts so")
    args = parser.parse_args()

    riggers = {up: Rigger(template="auto", up=up) for up in args.up}
    threshold = riggers[args.up[0]].landmark_finder.config.threshold
    wrong = Table(title=f"models taken wrongly (a humanoid at likelihood >= {threshold})")
    for column in ("model", "humanoid", "humanoid-named", *(f"--up {up}" for up in args.up)):
        wrong.add_column(column)
    counts = Table(title="humanoids found / others taken for one")
    for column in ("folder", *(f"--up {up}" for up in args.up)):
        counts.add_column(column)
    for folder in args.data:
        truth = {name: humanoid for name, humanoid in categories(folder).items() if not name.startswith(tuple(args.exclude_prefix))
                 and (args.held_out is None or is_held_out(name, args.held_out))}
        found = {up: [0, 0] for up in args.up}
        for name, humanoid in truth.items():
            scores = {up: likelihood(rigger, folder / f"{name}.obj") for up, rigger in riggers.items()}
            for up, score in scores.items():
                found[up][0 if humanoid else 1] += score >= threshold
            if any((score >= threshold) != humanoid for score in scores.values()):
                artist = read_rignet(folder / f"{name}_rig.txt")[0]
                named = landmark_joints(artist)
                wrong.add_row(name, "yes" if humanoid else "no", "yes" if named is not None else "no",
                              *(f"{scores[up]:.2f}" for up in args.up))
        humanoids = sum(truth.values())
        counts.add_row(f"{folder.name} ({humanoids} humanoids, {len(truth) - humanoids} others)",
                       *(f"{found[up][0]} / {found[up][1]}" for up in args.up))
    console = Console()
    console.print(wrong)
    console.print(counts)


if __name__ == "__main__":
    main()
