"""Batch throughput: models per minute with 1 and 2 workers on the same folder, and peak memory.

    python benchmarks/batch.py [--data ../shared/data/rigged] [--models 4] [--workers 1 2 default]
                               [--repeat 1] [--skeletons]

The folder is the `--models` smallest OBJ models of `--data` (linked, not copied). Each worker count
runs `rig-batch` in a child process into a fresh output folder ("default": without `--workers`),
and the time is the whole run as a user waits for it: worker start, model loading, every file. With
`--repeat`, the worker counts take turns, round after round, so that a machine whose load changes
weighs on each alike, and each row shows its median run. `--skeletons` skins to the models' own
`_rig.txt` skeletons instead of generating them. Peak memory is the largest resident set among the
batch's processes, read while they run: a worker, since the batch process itself loads no model.
"files allow" is the ratio to the first row that the files' own times give with no start-up: the
workers' count times how much slower a file is when they share the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=SHARED / "data" / "rigged")
    parser.add_argument("--models", type=int, default=4)
    parser.add_argument("--workers", nargs="+", default=["1", "2"], help="worker counts, or default")
    parser.add_argument("--repeat", type=int, default=1, help="rounds; each row shows its median run")
    parser.add_argument("--skeletons", action="store_true", help="skin to the given skeletons, do not generate")
    args = parser.parse_args()
    models = sorted((p for p in args.data.glob("*.obj") if p.with_name(f"{p.stem}_rig.txt").is_file()),
                    key=lambda p: p.stat().st_size)[: args.models]

    with tempfile.TemporaryDirectory() as scratch:
        inputs, skeletons = Path(scratch, "in"), Path(scratch, "skeletons")
        inputs.mkdir()
        skeletons.mkdir()
        for model in models:
            (inputs / model.name).symlink_to(model.resolve())
            (skeletons / f"{model.stem}_rig.txt").symlink_to(model.with_name(f"{model.stem}_rig.txt").resolve())
        options = ["--skeletons", str(skeletons)] if args.skeletons else []
        rounds = [[run(inputs, Path(scratch, f"out{n}-{r}"), n, options) for n in args.workers]
                  for r in range(args.repeat)]
    runs = [sorted(runs, key=lambda run: run[1])[len(runs) // 2] for runs in zip(*rounds)]
    if args.repeat > 1:  # each round's ratios to its own first row, as a busy machine skews the seconds
        for r, row in enumerate(rounds):
            print(f"round {r + 1}: " + ", ".join(f"{n}: {seconds:.1f} s ({row[0][1] / seconds:.2f}x)"
                                                  for n, (_, seconds, _, _) in zip(args.workers, row)))

    table = Table(title=f"rig-batch on {len(models)} models ({'given' if args.skeletons else 'generated'} skeletons), "
                        f"{os.cpu_count()} cores")
    for column in ("workers", "rigged", "wall s", "models/min", "vs first row", "files allow", "mean s/model",
                   "peak MB/worker"):
        table.add_column(column, justify="right")
    for n, (rigged, seconds, per_model, peak_mb) in zip(args.workers, runs):
        rate = rigged / seconds * 60
        ratio = rate / (runs[0][0] / runs[0][1] * 60) if runs[0][0] else float("nan")
        # The ratio the files' own times would give with start-up free: n files at a time, each slower
        # when the workers share the machine's memory and caches.
        counted = n.isdigit() and args.workers[0].isdigit()
        allow = f"{int(n) / int(args.workers[0]) * runs[0][2] / per_model:.2f}x" if counted else "-"
        table.add_row(n, f"{rigged}/{len(models)}", f"{seconds:.1f}", f"{rate:.2f}", f"{ratio:.2f}x", allow,
                      f"{per_model:.2f}", f"{peak_mb:.0f}")
    Console().print(table)


def run(inputs: Path, out: Path, workers: str, options: list[str]) -> tuple[int, float, float, float]:
    """Files rigged, wall seconds, mean seconds per rigged file, and peak resident MB of one batch."""
    report = out.with_suffix(".json")
    count = [] if workers == "default" else ["--workers", workers]
    command = [sys.executable, "-m", "rigcli.cli.batch", str(inputs), "-o", str(out), *count,
               "--report", str(report), *options]
    start = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL)
    # The workers are the fork server's children, which the batch never waits for, so wait4's usage
    # leaves them out: their high-water marks are read while they run.
    peak_kib = 0
    while (done := os.waitpid(child.pid, os.WNOHANG))[0] == 0:
        peak_kib = max([peak_kib, *map(high_water_kib, descendants(child.pid))])
        time.sleep(0.05)  # finer than a file's time, so the wall time is not rounded up to the poll
    status = done[1]
    seconds = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) == 2:  # a model is missing: rig-batch has said which
        sys.exit(2)
    files = json.loads(report.read_text())["files"]
    rigged = [entry for entry in files if entry["status"] == "ok"]
    per_model = sum(entry["seconds"] for entry in rigged) / max(len(rigged), 1)
    return len(rigged), seconds, per_model, peak_kib / 1024


def descendants(root: int) -> list[int]:
    """The processes below `root`, from each process's parent in /proc."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    below, frontier = [], [root]
    while frontier:
        frontier = [pid for pid, parent in parents.items() if parent in frontier]
        below += frontier
    return below


def high_water_kib(pid: int) -> int:
    """A process's peak resident memory so far (VmHWM), 0 once it has gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0
    return next((int(line.split()[1]) for line in status.splitlines() if line.startswith("VmHWM:")), 0)


if __name__ == "__main__":
    main()
