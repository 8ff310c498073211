"""`rig`'s stages as they run, on a terminal: a spinner while each works, then the seconds it took."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

from rich.console import Console
from rich.progress import Progress, ProgressColumn, SpinnerColumn, Task, TaskID, TextColumn
from rich.text import Text

from rigcli.stages import watching


@contextlib.contextmanager
def stage_display(quiet: bool = False) -> Iterator[None]:
    """Show the stages run in the block, where stderr is a terminal and the command is not `quiet`;
    elsewhere (a pipe, a log file, a batch worker) show nothing."""
    if quiet or not sys.stderr.isatty():
        yield
        return
    columns = SpinnerColumn(finished_text="[green]✓"), TextColumn("{task.description:<16}"), SecondsColumn()
    with Progress(*columns, console=Console(stderr=True)) as progress, watching(StageDisplay(progress)):
        yield


class StageDisplay:
    """A row of `progress` for each stage, from its start to its end."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.running: list[TaskID] = []

    def started(self, name: str) -> None:
        self.running.append(self.progress.add_task(name, total=1, seconds=None))

    def finished(self, name: str, seconds: float) -> None:
        self.progress.update(self.running.pop(), completed=1, seconds=seconds)


class SecondsColumn(ProgressColumn):
    """The seconds a stage has run, or once it is done those it took itself (stages inside it left out)."""

    def render(self, task: Task) -> Text:
        seconds = task.fields["seconds"] if task.finished else task.elapsed
        return Text(f"{seconds or 0.0:5.1f} s", style="progress.elapsed")
