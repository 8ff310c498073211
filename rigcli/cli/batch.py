"""`rig-batch IN_DIR -o OUT_DIR`: rig every mesh of a folder on a pool of workers."""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import signal
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import click
from rich.console import Console
from rich.progress import (
    BarColumn, MofNCompleteColumn, Progress, ProgressColumn, Task, TextColumn, TimeElapsedColumn, TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from rigcli.batch import (
    FAILED, OK, SKIPPED, STATUSES, TIMEOUT, Pool, Result, WorkerSettings, plan, succeeded, supervise,
    triage, write_report,
)
from rigcli.choices import FORMATS, SUPPORTED_EXTENSIONS
from rigcli.cli.common import EXIT_UNAVAILABLE, EXIT_USER_ERROR, run
from rigcli.cli.options import rigger_options
from rigcli.errors import ModelMissing, RigcliError
from rigcli.io.atomic import check_writable
from rigcli.threads import default_workers
from rigcli.workers import ProcessPool, RayMissing, RayPool

log = logging.getLogger("rigcli")


def parse_formats(context: click.Context, parameter: click.Parameter, value: str) -> list[str]:
    names = list(dict.fromkeys(name.strip().lower() for name in value.split(",") if name.strip()))
    unknown = [name for name in names if name not in FORMATS]
    if unknown or not names:
        raise click.BadParameter(f"{', '.join(unknown) or value!r}: choose from {', '.join(FORMATS)}")
    return names


@click.command(name="rig-batch")
@click.argument("in_dir", metavar="IN_DIR", type=click.Path(path_type=Path))
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(path_type=Path),
              help="Folder for the rigged files; IN_DIR's tree is mirrored in it.")
@click.option("--workers", type=click.IntRange(min=1),
              help="Worker processes, sharing the cores [default: one a core, as memory allows; with --ray, "
                   "one per cluster CPU].")
@click.option("--format", "formats", default="glb", show_default=True, callback=parse_formats,
              help=f"Comma-separated output formats: {', '.join(FORMATS)} (_rig.txt).")
@click.option("--skeletons", type=click.Path(path_type=Path),
              help="Use the given skeletons in this folder, mirroring IN_DIR (a/b_rig.txt for a/b.obj), "
                   "instead of generating them.")
@click.option("--recursive", is_flag=True, help="Also rig the meshes in IN_DIR's subfolders.")
@click.option("--skip-existing", is_flag=True, help="Skip files whose outputs all exist and are whole (resume a batch).")
@click.option("--timeout", type=click.FloatRange(min=0, min_open=True), metavar="S",
              help="Seconds one file may take; then its worker is stopped and replaced.")
@click.option("--report", type=click.Path(path_type=Path), help="Write a JSON report of every file here.")
@click.option("--motion", "motion_path", type=click.Path(path_type=Path), metavar="CLIP.bvh",
              help="Play this BVH motion capture on every rig (humanoids; .glb, .gltf and .fbx outputs).")
@click.option("--ray", "ray_address", metavar="ADDRESS",
              help="Run the workers on the Ray cluster at ADDRESS ('auto': the one started on this machine).")
@rigger_options
def command(in_dir: Path, out_dir: Path, workers: int | None, formats: list[str], up: str | None, ordering: str,
            generator: str, template: str, skeletons: Path | None, recursive: bool, skip_existing: bool, timeout: float | None,
            report: Path | None, ray_address: str | None, motion_path: Path | None) -> int:
    """Rig every mesh file (OBJ, PLY, STL, OFF, GLB, GLTF, FBX) in IN_DIR into OUT_DIR.

    Exit code 0 when every file is rigged (now or, with --skip-existing, before), 1 when any failed
    or timed out (see --report), 2 when a model it needs is not installed or Ray is missing.
    """
    if skeletons is not None and template != "none":
        raise click.UsageError("--skeletons and --template both give the skeletons: choose one")
    if report is not None:
        check_writable(report)
    tasks = plan(in_dir, out_dir, [FORMATS[name] for name in formats], recursive, skeletons)
    if not tasks:
        hint = "" if recursive else "; add --recursive to look in subfolders"
        raise RigcliError(f"no mesh files ({', '.join(SUPPORTED_EXTENSIONS)}) in {in_dir}{hint}")
    make_folder(out_dir)
    todo, results = triage(tasks, skip_existing)
    motion = None
    if motion_path is not None:
        from rigcli.export.retarget import motion_roles  # only for a clip: the batch's own process rigs nothing
        from rigcli.io.bvh import read_bvh

        motion = read_bvh(motion_path)
        motion_roles(motion)  # a clip that is no humanoid's fails before any file is rigged
    settings = WorkerSettings({"ordering": ordering, "generator": generator, "up": up, "template": template},
                              generate=skeletons is None, motion=motion)
    start = time.perf_counter()
    try:
        with progress(in_dir.resolve(), len(tasks), results) as show:

            def record(result: Result) -> None:
                results.append(result)
                show(result)

            if todo:
                with make_pool(ray_address, workers, settings) as pool:
                    supervise(pool, todo, timeout, record)
    except (ModelMissing, RayMissing) as error:
        click.echo(f"rig-batch: {error}", err=True)
        return EXIT_UNAVAILABLE
    finally:
        if report is not None:
            write_report(report, results)
    Console().print(summary(results, in_dir.resolve(), out_dir.resolve(), time.perf_counter() - start))
    return 0 if succeeded(results) else EXIT_USER_ERROR


def make_pool(ray_address: str | None, workers: int | None, settings: WorkerSettings) -> Pool:
    """Actors on the Ray cluster at `ray_address`, else processes on this machine."""
    if ray_address is not None:
        return RayPool(ray_address, workers, settings)
    return ProcessPool(workers or default_workers(), settings)


def make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise RigcliError(f"cannot make output folder {folder}: {error.strerror or error}") from error
    if not os.access(folder, os.W_OK | os.X_OK):
        raise RigcliError(f"output folder {folder} is not writable")


def describe(result: Result, root: Path) -> str:
    """One line about one file, as a log line or above the progress bar."""
    name = result.source.relative_to(root)
    if result.status == OK:
        return f"{name}: {result.joints} joints in {result.seconds:.1f} s"
    return f"{name}: {result.status}: {result.error}"


class RateColumn(ProgressColumn):
    def render(self, task: Task) -> Text:
        return Text(f"{task.speed * 60:.1f} files/min" if task.speed else "- files/min", style="progress.data.speed")


@contextlib.contextmanager
def progress(root: Path, total: int, settled: list[Result]) -> Iterator[Callable[[Result], None]]:
    """A function that shows each result as it comes: a progress bar on a terminal, else log lines.

    The files `settled` before any work (skipped, clashing) are shown first and counted as done.
    """
    console = Console(stderr=True)
    counts = Counter(result.status for result in settled)
    if not console.is_terminal:
        if counts[SKIPPED]:
            log.info("skipping %d of %d files: their outputs exist", counts[SKIPPED], total)
        number = itertools.count(counts[SKIPPED] + 1)
        for result in settled:
            if result.status != SKIPPED:
                log.warning("[%d/%d] %s", next(number), total, describe(result, root))

        def show(result: Result) -> None:
            level = logging.INFO if result.status == OK else logging.WARNING
            log.log(level, "[%d/%d] %s", next(number), total, describe(result, root))
            for warning in result.warnings:
                log.warning("%s", warning)

        yield show
        return

    def tally() -> str:
        return ", ".join(f"{counts[status]} {status}" for status in STATUSES if counts[status])

    columns = (TextColumn("rigging"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[tally]}"),
               RateColumn(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    with Progress(*columns, console=console) as bar:
        for result in settled:
            if result.status != SKIPPED:
                console.print(describe(result, root), markup=False, highlight=False)
        task = bar.add_task("rigging", total=total, completed=len(settled), tally=tally())

        def show(result: Result) -> None:
            counts[result.status] += 1
            for line in ([] if result.status == OK else [describe(result, root)]) + list(result.warnings):
                console.print(line, markup=False, highlight=False)
            bar.update(task, advance=1, tally=tally())

        yield show


STYLES = {OK: "green", SKIPPED: "dim", FAILED: "red", TIMEOUT: "yellow"}


def summary(results: list[Result], root: Path, out_root: Path, seconds: float) -> Table:
    """Every input with its status, time, joints, bones, and its outputs or its error."""
    counts = Counter(result.status for result in results)
    rate = counts[OK] / max(seconds, 1e-9) * 60
    table = Table(
        title=f"rig-batch: {len(results)} files in {seconds:.0f} s",
        caption=", ".join(f"{counts[status]} {status}" for status in STATUSES if counts[status])
        + f"; {rate:.1f} rigged per minute",
    )
    for column in ("file", "status", "seconds", "joints", "bones", "outputs or error"):
        table.add_column(column, justify="right" if column in ("seconds", "joints", "bones") else "left")
    for result in sorted(results, key=lambda result: result.source):
        detail = result.error or ", ".join(str(path.relative_to(out_root)) for path in result.outputs)
        table.add_row(
            Text(str(result.source.relative_to(root))),
            Text(result.status, style=STYLES[result.status]),
            "" if result.status == SKIPPED else f"{result.seconds:.1f}",
            "" if result.joints is None else str(result.joints),
            "" if result.bones is None else str(result.bones),
            Text(detail),
        )
    return table


def main() -> None:
    # Stopped by SIGTERM (kill, a job scheduler), a batch cleans up as after Ctrl-C: workers stopped, no partial file.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    run(command)


if __name__ == "__main__":
    main()
