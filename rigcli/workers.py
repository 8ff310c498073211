"""Where a batch's workers run: processes on this machine, or actors on a Ray cluster.

Both are a `rigcli.batch.Pool` of slots for `supervise`: start a worker in a slot, submit it a task,
wait for events, stop it whatever it is doing. Each worker is a `Worker` (one `Rigger`, models
loaded once) with one OpenMP/BLAS thread (rigcli.threads). Local workers are forked from a server
that has imported the pipeline once.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import select
import signal
import socket
import threading
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

from rigcli.batch import Died, Event, Task, Worker, WorkerSettings
from rigcli.errors import RigcliError
from rigcli.threads import environment, thread_variables


# What the fork server imports once for every worker it forks: the pipeline and its libraries, and
# those of the batch's command (click, rich), which multiprocessing runs again in each worker as its
# main module.
PRELOAD = ["rigcli.workers", "rigcli.pipeline", "rigcli.skeleton.generate", "rigcli.skeleton.geometric",
           "click", "rich.console", "rich.progress", "rich.table"]


class RayMissing(RigcliError):
    """`--ray` was asked for, but Ray is not installed."""


class ProcessPool:
    """`size` worker processes on this machine, each talking to the batch over its own pipe."""

    def __init__(self, size: int, settings: WorkerSettings) -> None:
        self.size, self.settings = size, settings
        # Forked from a server that has imported the pipeline once, so a worker (or its replacement)
        # starts at once instead of importing it all again beside the others; the server is a fresh
        # interpreter, which shares no locks or threads with the batch's own process. It starts with
        # the first worker, in its environment, so one batch process holds one pool.
        self.context = multiprocessing.get_context("forkserver")
        self.context.set_forkserver_preload(PRELOAD)
        self.workers: dict[int, tuple[BaseProcess, Connection]] = {}

    def start(self, slot: int) -> None:
        ours, theirs = self.context.Pipe()
        process = self.context.Process(
            target=serve, args=(theirs, self.settings, os.getpid()), name=f"rig-batch worker {slot}", daemon=True
        )
        # The fork server inherits the environment as it starts; BLAS reads it once, when numpy is imported.
        with environment(thread_variables()):
            process.start()
        theirs.close()
        self.workers[slot] = (process, ours)

    def submit(self, slot: int, task: Task) -> None:
        with contextlib.suppress(OSError):  # a worker that has just died: its death is the next event
            self.workers[slot][1].send(task)

    def wait(self, timeout: float | None) -> list[tuple[int, Event]]:
        slots = {connection: slot for slot, (_, connection) in self.workers.items()}
        events = []
        for connection in multiprocessing.connection.wait(list(slots), timeout):
            slot = slots[connection]
            try:
                events.append((slot, connection.recv()))
            except (EOFError, OSError):  # its end of the pipe closed: the worker died
                events.append((slot, Died(self.end(slot))))
        return events

    def stop(self, slot: int) -> None:
        if slot in self.workers:
            self.end(slot)

    def end(self, slot: int) -> str:
        """Kill the worker in `slot` and whatever it started (its process group); how it ended."""
        process, connection = self.workers.pop(slot)
        with contextlib.suppress(ProcessLookupError):  # no group of its own yet while it starts
            os.killpg(process.pid, signal.SIGKILL)
        process.kill()
        process.join()
        connection.close()
        return exit_reason(process.exitcode)

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc_info: object) -> None:
        for slot in list(self.workers):
            self.stop(slot)


def serve(connection: Connection, settings: WorkerSettings, batch: int) -> None:
    """A worker process's life: load the models, then rig each task it is sent until the batch goes."""
    # A group of its own: Ctrl-C on the batch's terminal does not reach it (the batch stops its workers
    # and cleans up after them), and stopping it also stops the readers it starts (FBX).
    os.setpgrp()
    die_with(batch)
    worker = Worker(settings)
    with contextlib.suppress(EOFError, OSError):
        connection.send(worker.warm_up())
        while True:
            connection.send(worker.rig(connection.recv()))


def die_with(batch: int) -> None:
    """Kill this worker and what it started (its process group) the moment the batch process `batch`
    ends, even by SIGKILL, so that no worker rigs or writes after its batch is gone: a thread waits
    for the batch's end on a pidfd. (The batch is not its parent, the fork server is, which lives
    as long as its workers do.) Where there are no pidfds (Linux before 5.3, other systems), the
    batch's pipe closing ends the worker once its file is done."""
    try:
        handle = os.pidfd_open(batch)
    except ProcessLookupError:  # it has ended already
        os._exit(1)
    except (AttributeError, OSError):
        return

    def watch() -> None:
        select.select([handle], [], [])
        os.killpg(0, signal.SIGKILL)

    threading.Thread(target=watch, name="batch watch", daemon=True).start()


def exit_reason(code: int | None) -> str:
    if code is not None and code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


class RayPool:
    """Workers as actors on a running Ray cluster at `address` ("auto": the one on this machine).

    `size` defaults to one actor per cluster CPU. Inputs, outputs and rigcli must be at the same
    paths on every node. Leaving only disconnects this batch: the cluster goes on.
    """

    def __init__(self, address: str, size: int | None, settings: WorkerSettings) -> None:
        try:
            import ray
        except ImportError as error:
            raise RayMissing("--ray needs Ray: pip install 'rigcli[ray]'") from error
        try:
            check_reachable(address)
            ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False)
        except Exception as error:  # Ray raises several kinds for an address it cannot reach
            raise RigcliError(f"cannot connect to the Ray cluster at {address}: {first_line(error)}") from error
        self.ray = ray
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.size = size or cpus
        self.settings = settings
        # Each actor is a worker of one thread: a crashed or killed one is replaced by `supervise`, never by Ray.
        self.actor = ray.remote(max_restarts=0, max_task_retries=0)(Worker).options(
            num_cpus=1, runtime_env={"env_vars": thread_variables()}
        )
        self.actors: dict[int, object] = {}
        self.calls: dict[object, int] = {}  # ObjectRef of each call in flight -> its slot

    def start(self, slot: int) -> None:
        self.actors[slot] = self.actor.remote(self.settings)
        self.calls[self.actors[slot].warm_up.remote()] = slot

    def submit(self, slot: int, task: Task) -> None:
        self.calls[self.actors[slot].rig.remote(task)] = slot

    def wait(self, timeout: float | None) -> list[tuple[int, Event]]:
        done, _ = self.ray.wait(list(self.calls), num_returns=1, timeout=timeout)
        events = []
        for call in done:
            slot = self.calls.pop(call)
            try:
                events.append((slot, self.ray.get(call)))
            except self.ray.exceptions.RayError as error:
                events.append((slot, Died(first_line(error))))
        return events

    def stop(self, slot: int) -> None:
        if slot in self.actors:
            self.ray.kill(self.actors.pop(slot))
            self.calls = {call: other for call, other in self.calls.items() if other != slot}

    def __enter__(self) -> RayPool:
        return self

    def __exit__(self, *exc_info: object) -> None:
        for slot in list(self.actors):
            self.stop(slot)
        self.ray.shutdown()


def check_reachable(address: str) -> None:
    """Raise `OSError` when nothing listens at a HOST:PORT address: `ray.init` would wait for minutes."""
    host, _, port = address.split("://")[-1].rpartition(":")  # also ray://HOST:PORT
    if host and port.isdigit():
        socket.create_connection((host, int(port)), timeout=10).close()


def first_line(error: BaseException) -> str:
    lines = str(error).strip().splitlines()
    return lines[0] if lines else type(error).__name__
