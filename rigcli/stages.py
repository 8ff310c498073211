"""The pipeline's stages (loading, remesh, skeleton, skinning, writing), timed as they run for whoever
watches: `rig`'s display on a terminal, the end-to-end benchmark. Nobody watches in a batch worker."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol

log = logging.getLogger("rigcli")


class Watcher(Protocol):
    def started(self, name: str) -> None: ...

    def finished(self, name: str, seconds: float) -> None: ...


watchers: list[Watcher] = []
# The stages running, innermost last, each with the seconds its nested stages took so far.
running: list[list[float]] = []


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Time the block as the stage `name`. A stage that starts inside another (the remesh a skeleton
    needs first) counts for itself alone: the outer stage's seconds leave it out."""
    for watcher in watchers:
        watcher.started(name)
    start = time.perf_counter()
    running.append([0.0])
    try:
        yield
    finally:
        elapsed = time.perf_counter() - start
        seconds = elapsed - running.pop()[0]
        if running:
            running[-1][0] += elapsed
        log.debug("%s: %.2f s", name, seconds)
        for watcher in watchers:
            watcher.finished(name, seconds)


@contextmanager
def watching(watcher: Watcher) -> Iterator[None]:
    """Tell `watcher` of every stage run in the block."""
    watchers.append(watcher)
    try:
        yield
    finally:
        watchers.remove(watcher)
