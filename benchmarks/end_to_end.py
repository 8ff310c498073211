"""End to end: the seconds and peak memory of each stage of `rig`, on meshes of 5k to 1M faces.

    python benchmarks/end_to_end.py [--sizes 5k,20k,100k[,1m]] [--models magicarticulate_boy|all|none]
                                    [--generator learned[,geometric]]
                                    [--repeat 1] [--json OUT.json]

Each size is a procedural humanoid (rigcli.data.synth) meshed to about that many faces, midpoint
subdivided past 100k; `--models` adds the ../shared/data/unrigged models by name. Every input is
rigged once per `--generator` value, the first (by default the shipped model) being the one the others' times are compared with, each run in a fresh process as
a user runs `rig`: interpreter start-up and imports included, outputs written to a GLB. The stages
and their seconds are the pipeline's own (rigcli.stages); "start-up" is the rest of the process's
time: the interpreter, imports, the final line. A stage's peak is the largest resident memory of the
process while it ran (the kernel's high-water mark, reset as it starts; see peak_memory.py), and
"peak" the whole process's. 1M faces take minutes with the learned models; ask for them by name.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
UNRIGGED = SHARED / "data" / "unrigged"
CACHE = Path(tempfile.gettempdir()) / "rigcli-end-to-end"
# The pipeline's stages in the order they run; any others follow.
ORDER = ("loading", "up axis", "proxy", "loading models", "voxels", "remesh", "sampling", "skeleton",
         "skinning", "carrying weights", "writing", "preview")
# Faces up to which the humanoid is meshed directly; larger sizes subdivide it (each split makes 4 faces of 1).
MESHED = 100_000


def main() -> None:
    if sys.argv[1:2] == ["--child"]:  # before parsing: the rest are rig's arguments, --generator included
        return child(Path(sys.argv[2]), sys.argv[3:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="5k,20k,100k", help="faces of the procedural meshes: 5k,20k,100k,1m")
    parser.add_argument("--models", default="magicarticulate_boy",
                        help=f"models of {UNRIGGED} by name, comma-separated, or all, or none")
    parser.add_argument("--generator", default="learned", help="skeleton generators, comma-separated")
    parser.add_argument("--repeat", type=int, default=1, help="runs per setting; the median's is shown")
    parser.add_argument("--json", type=Path, help="also write every run's figures here")
    args = parser.parse_args()

    from rich.console import Console

    inputs = [procedural(count(size)) for size in args.sizes.split(",") if size] + shared_models(args.models)
    settings = args.generator.split(",")
    console = Console()
    if not console.is_terminal:
        console = Console(width=200)  # a column per stage: wider than a terminal's 80
    runs = []
    for path, generator in itertools.product(inputs, settings):
        repeats = [rig_once(path, generator) for _ in range(args.repeat)]
        run = sorted(repeats, key=lambda r: r["seconds"])[len(repeats) // 2]
        run.update(input=path.stem, faces=faces(path), generator=generator,
                   all_seconds=[r["seconds"] for r in repeats])
        runs.append(run)
        console.print(f"{path.stem} {generator}: {run['seconds']:.1f} s, {run['peak']:.0f} MiB"
                      + ("" if run["code"] == 0 else f" (exit {run['code']}: {run['error']})"))
    console.print(table(runs, settings[0], "seconds"))
    console.print(table(runs, settings[0], "peak"))
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))


def rig_once(path: Path, generator: str) -> dict:
    """`rig PATH -o OUT.glb` in a fresh process: its seconds, peak MiB, exit code and stages."""
    with tempfile.TemporaryDirectory() as folder:
        timings = Path(folder) / "stages.json"
        command = [sys.executable, __file__, "--child", str(timings), str(path), "-o", f"{folder}/out.glb",
                   "--generator", generator]
        start = time.perf_counter()
        with open(Path(folder) / "stderr", "w") as stderr:
            process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr)
            _, status, usage = os.wait4(process.pid, 0)  # the child's own resource use, its peak memory among it
        seconds = time.perf_counter() - start
        error = (Path(folder) / "stderr").read_text().strip().splitlines()
        stages = json.loads(timings.read_text()) if timings.is_file() else {}
    return {"seconds": seconds, "cpu": usage.ru_utime + usage.ru_stime, "peak": usage.ru_maxrss / 1024,
            "code": os.waitstatus_to_exitcode(status),
            "error": error[-1] if error else "", "stages": stages}


def child(timings: Path, args: list[str]) -> None:
    """Run `rig` with `args` here, writing each stage's seconds and peak MiB to `timings` as it ends."""
    sys.path.insert(0, str(Path(__file__).parent))
    from peak_memory import status_mib

    from rigcli.cli.common import run
    from rigcli.cli.rig import command

    stages: dict[str, dict[str, float]] = {}
    peaks: list[float] = []  # per running stage, its peak so far

    class Recorder:
        def started(self, name: str) -> None:
            if peaks:
                peaks[-1] = max(peaks[-1], status_mib("VmHWM"))
            Path("/proc/self/clear_refs").write_text("5")  # the high-water mark starts again from here
            peaks.append(0.0)

        def finished(self, name: str, seconds: float) -> None:
            peak = max(peaks.pop(), status_mib("VmHWM"))
            if peaks:
                peaks[-1] = max(peaks[-1], peak)
            entry = stages.setdefault(name, {"seconds": 0.0, "peak": 0.0})
            entry["seconds"] += seconds
            entry["peak"] = max(entry["peak"], peak)

    try:
        from rigcli.stages import watching
    except ImportError:  # a rigcli from before stages were reported: totals only
        watching = None
    try:
        if watching is None:
            run(command, args)
        else:
            with watching(Recorder()):
                run(command, args)
    finally:
        timings.write_text(json.dumps(stages))


def table(runs: list[dict], baseline: str, field: str):
    """Each run a row, each stage's `field` (seconds or peak MiB) a column, with the total and,
    for seconds, its ratio to the `baseline` setting's run on the same input and the CPU seconds
    of the process (which a busy machine changes less than the wall-clock time)."""
    from rich.table import Table

    names = sorted({name for run in runs for name in run["stages"]},
                   key=lambda name: ORDER.index(name) if name in ORDER else len(ORDER))
    seconds = field == "seconds"
    result = Table(title="seconds per stage" if seconds else "peak resident MiB per stage")
    for column in ("input", "faces", "generator", *names, "start-up" if seconds else None,
                   "total" if seconds else "peak", "× first" if seconds else None, "cpu" if seconds else None):
        if column is not None:
            result.add_column(column, justify="left" if column in ("input", "generator") else "right")
    base = {run["input"]: run["seconds"] for run in runs if run["generator"] == baseline}
    for run in runs:
        cells = [f"{run['stages'][name][field]:.{1 if seconds else 0}f}" if name in run["stages"] else ""
                 for name in names]
        if seconds:
            staged = sum(stage["seconds"] for stage in run["stages"].values())
            cells += [f"{run['seconds'] - staged:.1f}" if run["stages"] else "", f"{run['seconds']:.1f}",
                      f"{run['seconds'] / base[run['input']]:.2f}" if run["input"] in base else "",
                      f"{run['cpu']:.1f}"]
        else:
            cells.append(f"{run['peak']:.0f}")
        failed = "" if run["code"] == 0 else " (failed)"
        result.add_row(run["input"] + failed, f"{run['faces']:,}", run["generator"], *cells)
    return result


def count(size: str) -> int:
    """Faces from `5k`, `1m` or `20000`."""
    size = size.strip().lower()
    scale = {"k": 1_000, "m": 1_000_000}.get(size[-1], 1)
    return int(float(size.rstrip("km")) * scale)


def procedural(target: int) -> Path:
    """A procedural humanoid of about `target` faces as an OBJ, made once and kept in the cache."""
    path = CACHE / f"humanoid_{target}.obj"
    if path.is_file():
        return path
    import numpy as np
    import trimesh

    from rigcli.data.synth.body import body_mesh
    from rigcli.data.synth.humanoid import sample_humanoid

    draft = sample_humanoid(np.random.default_rng(0))
    lows, highs = zip(*(shape.bounds() for shape in draft.shapes))
    extent = float((np.max(highs, axis=0) - np.min(lows, axis=0)).max())
    splits = 0
    while target / 4**splits > MESHED:
        splits += 1
    meshed = target / 4**splits
    # Faces grow as the square of the voxels across: one coarse meshing says how many to take.
    probe = len(body_mesh(draft.shapes, voxel=extent / 64, blend=draft.blend)[1])
    vertices, faces = body_mesh(draft.shapes, voxel=extent / 64 * np.sqrt(probe / meshed), blend=draft.blend)
    for _ in range(splits):
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    CACHE.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(vertices, faces, process=False).export(path.with_suffix(".tmp.obj"))
    path.with_suffix(".tmp.obj").replace(path)
    return path


def shared_models(names: str) -> list[Path]:
    if names == "none" or not UNRIGGED.is_dir():
        return []
    if names == "all":
        return sorted(UNRIGGED.glob("*.obj"))
    return [UNRIGGED / f"{name}.obj" for name in names.split(",") if name]


def faces(path: Path) -> int:
    """Triangles of an OBJ once its polygons are split, counted from its lines without loading it."""
    with open(path, "rb") as file:
        return sum(len(line.split()) - 3 for line in file if line.startswith(b"f "))


if __name__ == "__main__":
    main()
