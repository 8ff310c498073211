"""Humanoid landmarks: how near `rig --template mixamo` and the generated skeleton with `--names mixamo`
put a humanoid's 15 main joints to the artist's.

    python benchmarks/landmarks.py [--data ../shared/data/rigged] [--held-out 20 --exclude-prefix mt_]
                                   [--landmarks weights/landmarks.pt] [--turns 8] [--json out.json]

On every humanoid of the folder (MANIFEST.tsv's category): per method, the mean and the worst
distance, as a share of the mesh's bounding-box diagonal, of the hips, the chest's top, neck, head,
both shoulders (the upper arms' heads), elbows, wrists, hips' leg joints, knees and ankles to the
artist's joints of the same roles; then per landmark its mean and worst over the models, and
the mean and the worst of those means. The artist's roles come from the joint names as retargeting
reads them (rigcli.export.retarget), the hips being the joint both up legs and the spine hang from
(`hips_by_structure`, as training's targets), or, where the names give none, from the skeleton's
shape (rigcli.skeleton.names); a landmark the artist lacks is left out, one a method lacks is missing.
Mixamo's Left is the character's, at +X as it faces +Z; an artist whose Left is at -X (the viewer's
left, `godot_platformer_player`) has its sides swapped first ("mirrored"); one facing along X
(`quaternius_Animated_Human`) is taken as it is.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from rigcli.data.dataset import is_held_out
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import landmarks_path
from rigcli.pipeline import Rigger
from rigcli.rig import Skeleton
from rigcli.skeleton.landmarks import LANDMARKS
from rigcli.skeleton.names import PREFIX, SIDES, SPINE
from rigcli.skeleton.train_landmarks import humanoid_names, landmark_joints, shape_landmark_joints

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
MAIN = ("Hips", "Spine2", "Neck", "Head", *(side + part for part in ("Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot")
                                             for side in SIDES))
METHODS = {"template mixamo": {"template": "mixamo"}, "generated + names mixamo": {"naming": "mixamo"}}


def artist_landmarks(truth: Skeleton) -> tuple[dict[str, np.ndarray], str]:
    """Role -> the artist's joint position, the character's left at +X, and whether the names or
    the shape gave the roles."""
    joints, source = landmark_joints(truth), "names"
    if joints is None:
        joints, source = shape_landmark_joints(truth.joints, truth.parents), "shape"
    found = {role: truth.joints[j] for role, j in zip(LANDMARKS, joints) if j >= 0} if joints is not None else {}
    if not found:
        return found, "none"
    apart = found["LeftUpLeg"] - found["RightUpLeg"] if "LeftUpLeg" in found and "RightUpLeg" in found else np.zeros(3)
    if apart[0] < -abs(apart[2]):  # legs apart along X, the left one at -X
        found = {other_side(role): at for role, at in found.items()}
        source += ", mirrored"
    return found, source


def other_side(role: str) -> str:
    """LeftArm for RightArm and the other way round; a role of the middle as it is."""
    for side, other in (("Left", "Right"), ("Right", "Left")):
        if role.startswith(side):
            return other + role[len(side):]
    return role


def named_positions(joints: np.ndarray, names) -> dict[str, np.ndarray]:
    """Role -> position of the joints named `mixamorig:<role>`; the chest's top is the highest spine joint named."""
    found = {name[len(PREFIX):]: joints[j] for j, name in enumerate(names) if name.startswith(PREFIX) and len(name) > len(PREFIX)}
    spine = [found[role] for role in SPINE if role in found]
    if spine:
        found["Spine2"] = spine[-1]
    return found


def landmark_table(results: dict[str, dict]) -> Table:
    """Per landmark, over the models that have it: the mean and the worst distance of each method."""
    table = Table(title="per landmark over the models (distance / bounding-box diagonal)")
    for column in ("landmark", *(f"{m.split()[0]} {k}" for m in METHODS for k in ("mean", "worst"))):
        table.add_column(column, justify="left" if column == "landmark" else "right")
    means = {m: [] for m in METHODS}
    for role in MAIN:
        cells = []
        for m in METHODS:
            found = [r[m]["distances"][role] for r in results.values() if role in r[m]["distances"]]
            means[m].append(np.mean(found) if found else np.nan)
            cells += [f"{100 * np.mean(found):.1f}%", f"{100 * max(found):.1f}%"] if found else ["", ""]
        table.add_row(role, *cells)
    table.add_row("mean / worst landmark", *(cell for m in METHODS for cell in (
        f"{100 * np.nanmean(means[m]):.1f}%", f"{100 * np.nanmax(means[m]):.1f}%")))
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--landmarks", type=Path, default=landmarks_path(), help="the landmark finder's checkpoint")
    parser.add_argument("--held-out", type=int, metavar="PERCENT", help="only the rigs training holds out at this percent")
    parser.add_argument("--exclude-prefix", nargs="+", default=[], help="leave out the models whose name starts so")
    parser.add_argument("--turns", type=int, default=Rigger.template_turns, help="turns of the body the landmarks average over")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    riggers = {method: Rigger(landmarks_checkpoint=args.landmarks, template_turns=args.turns, **settings)
               for method, settings in METHODS.items()}
    table = Table(title=f"humanoid landmarks on {args.data} (distance / bounding-box diagonal)")
    for column in ("model", "artist", *(f"{m.split()[0]} {k}" for m in METHODS for k in ("mean", "worst", "missing")), "s"):
        table.add_column(column, justify="left" if column in ("model", "artist") else "right")
    results: dict[str, dict] = {}
    for name in sorted(humanoid_names(args.data)):
        if name.startswith(tuple(args.exclude_prefix)) or (args.held_out is not None and not is_held_out(name, args.held_out)):
            continue
        mesh = load_mesh(args.data / f"{name}.obj")
        truth, _ = read_rignet(args.data / f"{name}_rig.txt", len(mesh.vertices))
        artist, source = artist_landmarks(truth)
        if not artist:  # neither its names nor its shape say which joint is which
            table.add_row(name, source, *[""] * (3 * len(METHODS) + 1))
            continue
        diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
        row, seconds = {"artist": source}, 0.0
        for method, rigger in riggers.items():
            start = time.perf_counter()
            skeleton = rigger.skeleton(mesh)
            seconds += time.perf_counter() - start
            found = named_positions(skeleton.joints, skeleton.names)
            scored = [role for role in MAIN if role in artist]
            distances = {role: float(np.linalg.norm(found[role] - artist[role])) / diagonal for role in scored if role in found}
            row[method] = {"distances": distances, "missing": [role for role in scored if role not in found],
                           "mean": float(np.mean(list(distances.values()))) if distances else float("nan"),
                           "worst": max(distances.values(), default=float("nan"))}
        results[name] = row
        table.add_row(name, source, *(cell for m in METHODS for cell in (
            f"{100 * row[m]['mean']:.1f}%", f"{100 * row[m]['worst']:.1f}%", str(len(row[m]["missing"])))), f"{seconds:.1f}")
    if results:
        table.add_row("all", "", *(cell for m in METHODS for cell in (
            f"{100 * np.nanmean([r[m]['mean'] for r in results.values()]):.1f}%",
            f"{100 * np.nanmax([r[m]['worst'] for r in results.values()]):.1f}%",
            str(sum(len(r[m]["missing"]) for r in results.values())))), "")
    Console().print(table)
    if results:
        Console().print(landmark_table(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
