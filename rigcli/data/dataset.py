"""Training samples from a folder of Articulation-XL2.0 NPZ shards (rigcli builds or the released data)."""

from __future__ import annotations

import os
import re
import zlib
from collections.abc import Iterator
from pathlib import Path

from rigcli.errors import InputError
from rigcli.io.npz import Sample, read_articulation_npz


def shard_paths(folder: str | os.PathLike) -> list[Path]:
    """The folder's `*.npz` shards in name order; `InputError` if it has none."""
    paths = sorted(Path(folder).glob("*.npz"))
    if not paths:
        raise InputError(f"{folder} holds no .npz shards")
    return paths


def iter_samples(folder: str | os.PathLike) -> Iterator[Sample]:
    """Every sample, one shard in memory at a time."""
    for path in shard_paths(folder):
        yield from read_articulation_npz(path)


def is_held_out(uuid: str, percent: int) -> bool:
    """A stable validation split by source model: a rig and its posed copies (`UUID_poseK`, see
    build.py) land on the same side, so validation never scores a pose of a mesh trained on."""
    source = re.sub(r"_pose\d+$", "", uuid)
    return zlib.crc32(source.encode()) % 100 < percent

