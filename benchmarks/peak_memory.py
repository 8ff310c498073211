"""Seconds and peak resident memory of one call, as the Linux kernel counts them.

Resident memory sees what numpy, scipy, torch and Blender allocate alike (tracemalloc sees only Python's
allocator). The peak is the kernel's high-water mark, reset just before the call, less the resident size
at that moment: what the call itself adds. Memory that earlier calls freed but the allocator kept would
hide part of it, so measure each call in a fresh process. Imports nothing from rigcli: Blender's Python
runs it too.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")


def measured(function: Callable[..., T], *args) -> tuple[T, float, float]:
    """`function(*args)`, the seconds it took and the MiB its peak resident memory added."""
    Path("/proc/self/clear_refs").write_text("5")  # resets the high-water mark (VmHWM) to the current size
    before = status_mib("VmRSS")
    start = time.perf_counter()
    result = function(*args)
    seconds = time.perf_counter() - start
    return result, seconds, status_mib("VmHWM") - before


def status_mib(field: str) -> float:
    """A memory field of /proc/self/status, in MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise KeyError(field)
