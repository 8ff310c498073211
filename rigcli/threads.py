"""How each of the pipeline's processes is set up: one OpenMP/BLAS thread, set before numpy loads,
and the libraries' warnings hidden.

The pipeline's products are small (a few thousand rows at most): a second BLAS thread makes them no
faster on an idle machine and much slower on a busy one, where the pool's threads wait on each other.
More cores are used by more processes (`rig-batch`'s workers), not by more threads.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from collections.abc import Iterator

# Read once by OpenMP (torch), OpenBLAS and MKL when a process imports them.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
# What one worker may need: its models loaded and a large mesh being rigged.
WORKER_GIB = 2.0


def thread_variables() -> dict[str, str]:
    """The environment that holds a process's OpenMP, BLAS and torch pools to one thread."""
    return dict.fromkeys(THREAD_VARIABLES, "1")


def use_one_thread() -> None:
    """Hold this process's pools to one thread, unless the user's environment says otherwise; before numpy loads."""
    for name, value in thread_variables().items():
        os.environ.setdefault(name, value)


def cpu_count() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def default_workers() -> int:
    """Worker processes a batch can run side by side here: one a core, as many as the memory
    available now holds at `WORKER_GIB` each."""
    available = available_gib()
    if available is None:
        return cpu_count()
    return max(1, min(cpu_count(), int(available // WORKER_GIB)))


def available_gib() -> float | None:
    """Memory that processes can have now without swapping, in GiB: the kernel's estimate, which
    counts the page cache it would drop (free memory alone leaves that out); None where unknown."""
    try:
        with open("/proc/meminfo") as meminfo:
            fields = dict(line.split(":", 1) for line in meminfo)
        return int(fields["MemAvailable"].split()[0]) / 2**20
    except (OSError, KeyError, ValueError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2**30
    except (ValueError, OSError, AttributeError):
        return None


@contextlib.contextmanager
def environment(variables: dict[str, str]) -> Iterator[None]:
    """`variables` set in `os.environ` for the block, then restored."""
    saved = {name: os.environ.get(name) for name in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def hide_library_warnings() -> None:
    """Silence the libraries' warnings (numpy, trimesh) in this process: they mean nothing to the
    user and would garble `rig`'s display and a batch's progress; rigcli's own go through the log.
    Each process needs it (a batch worker starts afresh); `python -W` still shows them."""
    if not sys.warnoptions:
        warnings.simplefilter("ignore")
