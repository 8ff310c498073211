"""Rig a folder of meshes: plan each file's outputs, run the files on a supervised pool of workers, report.

Each worker keeps one `Rigger`, so its models load once; the pipeline's modules load in the workers
alone, so the batch's own process starts them at once and then only plans, waits and reports. A file
that fails, takes longer than the timeout or kills its worker is recorded and the batch goes on; a
hung or dead worker is replaced.
Writers go through `atomic_output`, so a file's outputs appear whole and together; `skip_existing`
still checks each existing one (`is_whole`), since a file can be damaged or foreign, and the
temporary files a killed writer leaves behind are removed, never taken as done.
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from rigcli.choices import SUPPORTED_EXTENSIONS
from rigcli.errors import ModelMissing, RigcliError
from rigcli.io.atomic import atomic_output, identities, leftover_temporaries
from rigcli.threads import hide_library_warnings

if TYPE_CHECKING:
    from rigcli.io.bvh import Motion

log = logging.getLogger("rigcli")

OK, SKIPPED, FAILED, TIMEOUT = "ok", "skipped", "failed", "timeout"
STATUSES = (OK, SKIPPED, FAILED, TIMEOUT)


@dataclass(frozen=True)
class Task:
    """One input file and the files to make of it. Paths are absolute, so a worker anywhere finds them."""

    source: Path
    outputs: tuple[Path, ...]
    skeleton: Path | None = None  # a given RigNet skeleton; None: the model generates one
    stale: tuple[Path, ...] = ()  # outputs that exist but are not whole, so the file is rigged again


@dataclass(frozen=True)
class Result:
    """What became of one input: a status from `STATUSES`, and the error line when it did not succeed."""

    source: Path
    status: str
    seconds: float = 0.0
    outputs: tuple[Path, ...] = ()
    joints: int | None = None
    bones: int | None = None
    error: str | None = None
    warnings: tuple[str, ...] = ()

    def to_json(self) -> dict:
        return {
            "input": str(self.source),
            "status": self.status,
            "seconds": round(self.seconds, 3),
            "joints": self.joints,
            "bones": self.bones,
            "outputs": [str(path) for path in self.outputs],
            "error": self.error,
            "warnings": list(self.warnings),
        }


def plan(
    in_dir: Path,
    out_dir: Path,
    suffixes: Sequence[str],
    recursive: bool = False,
    skeletons: Path | None = None,
) -> list[Task]:
    """A task for every mesh file in `in_dir`, in path order; its outputs mirror the tree under `out_dir`.

    in/a/b.obj becomes out/a/b.glb for suffix ".glb", with the skeleton skeletons/a/b_rig.txt when
    `skeletons` is given. Entries that are not folders are taken, so a broken link or a special file
    is reported rather than silently passed over. Files under `out_dir` are never inputs.
    """
    for folder, what in ((in_dir, "input"), (skeletons, "skeleton")):
        if folder is not None and not folder.is_dir():
            raise RigcliError(f"{what} folder {folder} {'is not a folder' if folder.exists() else 'does not exist'}")
    in_dir, out_dir = in_dir.resolve(), out_dir.resolve()
    skeletons = skeletons.resolve() if skeletons is not None else None
    if out_dir == in_dir:
        raise RigcliError("the output folder must not be the input folder: outputs would mix with the inputs")
    entries = in_dir.rglob("*") if recursive else in_dir.iterdir()
    sources = sorted(
        path for path in entries
        if path.suffix.lower() in SUPPORTED_EXTENSIONS and not path.is_dir() and out_dir not in path.parents
    )
    tasks = []
    for source in sources:
        relative = source.relative_to(in_dir)
        stem = relative.parent / relative.stem
        outputs = tuple(out_dir / f"{stem}{suffix}" for suffix in suffixes)
        skeleton = skeletons / f"{stem}_rig.txt" if skeletons is not None else None
        tasks.append(Task(source, outputs, skeleton))
    return tasks


def triage(tasks: Iterable[Task], skip_existing: bool) -> tuple[list[Task], list[Result]]:
    """The tasks to run, and the results of those that need no run.

    An input whose outputs would overwrite an input, or that an earlier one already writes (a.obj
    and a.fbx both make a.glb), fails; with `skip_existing`, one whose outputs all exist and are
    whole is skipped, and one with an output that is not whole is rigged again. Temporary files that
    killed writers left beside the outputs are removed.
    """
    if skip_existing:  # the writers' modules load only to look at outputs that exist
        from rigcli.export.formats import is_whole
    tasks = list(tasks)
    inputs = {key: path for task in tasks for path in (task.source, task.skeleton) if path is not None
              for key in identities(path)}
    writers: dict[Path, Path] = {}
    todo, settled = [], []
    for task in tasks:
        source = next((inputs[key] for path in task.outputs for key in identities(path) if key in inputs), None)
        other = next((writers[path] for path in task.outputs if path in writers), None)
        if source is not None:
            error = f"an output would overwrite the input {source}; choose another output folder"
            settled.append(Result(task.source, FAILED, error=error))
            continue
        if other is not None:
            error = f"{other.name} makes the same {task.outputs[0].name}; rename one of them"
            settled.append(Result(task.source, FAILED, error=error))
            continue
        writers.update(dict.fromkeys(task.outputs, task.source))
        remove_temporaries(task)
        existing = [path for path in task.outputs if path.is_file()] if skip_existing else []
        stale = tuple(path for path in existing if not is_whole(path))
        if existing and len(existing) == len(task.outputs) and not stale:
            settled.append(Result(task.source, SKIPPED, outputs=task.outputs))
        else:
            todo.append(replace(task, stale=stale))
    return todo, settled


def remove_temporaries(task: Task) -> None:
    """Delete what a writer killed mid-way left for `task`."""
    for output in task.outputs:
        for temporary in leftover_temporaries(output):
            temporary.unlink(missing_ok=True)


# What a worker reports besides results.


@dataclass(frozen=True)
class Ready:
    """A worker has loaded its models and takes tasks."""


@dataclass(frozen=True)
class Unavailable:
    """A worker cannot rig at all: a model it needs is not installed."""

    reason: str


@dataclass(frozen=True)
class Died:
    """A worker process ended without being asked to."""

    reason: str


Event = Ready | Unavailable | Died | Result


@dataclass(frozen=True)
class WorkerSettings:
    """How every worker of a batch rigs: as a `Rigger` made of the settings `rigger` (its keyword
    arguments), which each worker makes for itself."""

    rigger: dict[str, str]
    generate: bool = True  # skeletons are generated; False when every task gives its own
    motion: Motion | None = None  # played on every rig (each must be a humanoid's)


class Warnings(logging.Handler):
    """Collects the rigcli warnings of the file being rigged, to send back with its result."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


class Worker:
    """One worker's rigging: a `Rigger` whose models stay loaded from file to file.

    Made once per worker process; it takes over the process's rigcli log, whose warnings go back
    with each result instead of onto a terminal that shows the batch's progress.
    """

    def __init__(self, settings: WorkerSettings) -> None:
        # Imported here, in the worker's process: the batch's own never needs the pipeline's modules.
        from rigcli.pipeline import Rigger

        self.settings = settings
        self.rigger = Rigger(**settings.rigger)
        self.warnings = Warnings()
        logger = logging.getLogger("rigcli")
        logger.addHandler(self.warnings)
        logger.propagate = False
        hide_library_warnings()

    def warm_up(self) -> Ready | Unavailable:
        """Load the models now, and open3d, the slowest import of the stages, so that a file's time
        and timeout count that file's work only."""
        from rigcli.preprocess import raycasting

        try:
            if self.settings.generate and self.rigger.generator == "learned":
                self.rigger.joint_selector
                self.rigger.root_finder
            if self.settings.generate and self.rigger.template != "none":
                self.rigger.joint_selector
                self.rigger.landmark_finder
            if self.rigger.up_axis() == "auto":  # for any input that carries no up axis
                self.rigger.up_scorer
        except ModelMissing as error:
            return Unavailable(str(error))
        raycasting.open3d()
        return Ready()

    def rig(self, task: Task) -> Result:
        """Rig `task`'s file into its outputs. A file that cannot be rigged gives a FAILED result, never an exception."""
        self.warnings.messages.clear()
        for path in task.stale:
            log.warning("%s existed but is incomplete or unreadable: rigged again", path)
        start = time.perf_counter()
        try:
            rig = self.rigger.rig_file(task.source, task.outputs, task.skeleton, self.settings.motion)
        except Exception as error:  # whatever one file does, the worker goes on to the next
            reason = str(error) if isinstance(error, RigcliError) else f"{type(error).__name__}: {error}"
            return Result(task.source, FAILED, time.perf_counter() - start, error=reason,
                          warnings=tuple(self.warnings.messages))
        return Result(
            task.source, OK, time.perf_counter() - start, task.outputs,
            joints=len(rig.skeleton), bones=len(rig.skeleton.bones), warnings=tuple(self.warnings.messages),
        )


class Pool(Protocol):
    """Slots `0..size-1`, each holding at most one worker (see `rigcli.workers`)."""

    size: int

    def start(self, slot: int) -> None:
        """Start a worker in `slot`; a `Ready`, `Unavailable` or `Died` event follows."""

    def submit(self, slot: int, task: Task) -> None:
        """Give the ready worker in `slot` a task; its `Result` (or `Died`) event follows."""

    def wait(self, timeout: float | None) -> list[tuple[int, Event]]:
        """The events that arrive within `timeout` seconds (None: until one does), with their slots."""

    def stop(self, slot: int) -> None:
        """Kill the worker in `slot`, whatever it is doing; its pending events are dropped."""

    def __enter__(self) -> Pool:
        """The pool, whose workers are all stopped when the block ends."""

    def __exit__(self, *exc_info: object) -> None: ...


def supervise(pool: Pool, tasks: Sequence[Task], timeout: float | None, record: Callable[[Result], None]) -> None:
    """Rig `tasks` on `pool`'s workers, calling `record` with each result as it arrives.

    Each free worker takes the next task, the largest files first, so that no worker is left with a
    long one at the end while the others wait. One that spends more than `timeout` seconds on a file, or
    dies, is stopped, its file recorded (TIMEOUT or FAILED) and its partial outputs removed, and a
    fresh worker takes its slot. Raises `ModelMissing` when workers lack a model they need, and
    `RigcliError` when a worker cannot start.
    """
    pending = deque(sorted(tasks, key=input_size, reverse=True))
    running: dict[int, tuple[Task, float]] = {}
    starting: set[int] = set()

    def start(slot: int) -> None:
        if pending:
            pool.start(slot)
            starting.add(slot)

    def give_work(slot: int) -> None:
        if not pending:
            pool.stop(slot)
            return
        task = pending.popleft()
        pool.submit(slot, task)
        running[slot] = (task, time.monotonic())

    def lose(slot: int, status: str, error: str) -> None:
        task, started = running.pop(slot)
        pool.stop(slot)
        remove_temporaries(task)
        record(Result(task.source, status, time.monotonic() - started, error=error))
        start(slot)

    for slot in range(min(pool.size, len(pending))):
        start(slot)
    try:
        while running or starting:
            deadlines = [started + timeout for _, started in running.values()] if timeout is not None else []
            wait = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            for slot, event in pool.wait(wait):
                if isinstance(event, Ready):
                    starting.discard(slot)
                    give_work(slot)
                elif isinstance(event, Unavailable):
                    raise ModelMissing(event.reason)
                elif isinstance(event, Result):
                    running.pop(slot)
                    record(event)
                    give_work(slot)
                elif slot in starting:
                    raise RigcliError(f"a worker process could not start ({event.reason})")
                else:
                    lose(slot, FAILED, f"the worker rigging it died ({event.reason})")
            for slot, (_, started) in list(running.items()):
                if timeout is not None and time.monotonic() - started > timeout:
                    lose(slot, TIMEOUT, f"took longer than the {timeout:g} s timeout; its worker was stopped")
    finally:
        for slot in starting | running.keys():
            pool.stop(slot)
        for task, _ in running.values():
            remove_temporaries(task)


def input_size(task: Task) -> int:
    """Bytes of `task`'s input, which its time grows with; 0 for one that cannot be read (it fails fast)."""
    try:
        return task.source.stat().st_size
    except OSError:
        return 0


def succeeded(results: Iterable[Result]) -> bool:
    """Whether every file is rigged, now or before."""
    return all(result.status in (OK, SKIPPED) for result in results)


def write_report(path: Path, results: Iterable[Result]) -> None:
    """The JSON report: status counts, then every file in path order."""
    ordered = sorted(results, key=lambda result: result.source)
    report = {
        "counts": {status: sum(result.status == status for result in ordered) for status in STATUSES},
        "files": [result.to_json() for result in ordered],
    }
    with atomic_output(path) as temporary:
        temporary.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
