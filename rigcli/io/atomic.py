"""Outputs appear whole or not at all: write to a temporary name beside the target, then rename."""

from __future__ import annotations

import contextlib
import contextvars
import glob
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from rigcli.errors import RigcliError


def check_writable(path: str | os.PathLike) -> Path:
    """Fail early, before any work, when `path` cannot be written."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise RigcliError(f"output {path} is a folder, not a file")
    if not folder.is_dir():
        raise RigcliError(f"output folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise RigcliError(f"output folder {folder} is not writable")
    return path


def identities(path: str | os.PathLike) -> set[Path | tuple[int, int]]:
    """What names one file: its path with links resolved and, if it exists, its device and inode (hard links)."""
    path = Path(path)
    keys: set[Path | tuple[int, int]] = {path.resolve()}
    with contextlib.suppress(OSError):
        status = path.stat()
        keys.add((status.st_dev, status.st_ino))
    return keys


def check_not_input(output: str | os.PathLike, inputs: Iterable[str | os.PathLike | None]) -> None:
    """`RigcliError` when writing `output` would replace one of `inputs` (None entries are ignored)."""
    names = identities(output)
    for source in inputs:
        if source is not None and names & identities(source):
            raise RigcliError(f"output {output} is the input {source}: writing it would destroy the input")


TEMPORARY_SUFFIX = ".tmp"

# Inside `all_or_none`, the (temporary, target) pairs written but not yet renamed.
PENDING: contextvars.ContextVar[list[tuple[Path, Path]] | None] = contextvars.ContextVar("pending", default=None)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces `path`, on any error it is removed.

    Inside `all_or_none`, the rename waits until every output of that block is written.
    """
    path = check_writable(path)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMPORARY_SUFFIX)
    os.close(handle)
    temporary = Path(temporary)
    try:
        yield temporary
        os.chmod(temporary, 0o644)
        pending = PENDING.get()
        if pending is None:
            os.replace(temporary, path)
        else:
            pending.append((temporary, path))
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise RigcliError(f"cannot write {path}: {error.strerror or error}") from error
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def all_or_none() -> Iterator[None]:
    """The outputs written in this block appear together when it ends, or, if it fails, none of them does."""
    pending: list[tuple[Path, Path]] = []
    token = PENDING.set(pending)
    try:
        yield
    except BaseException:
        for temporary, _ in pending:
            temporary.unlink(missing_ok=True)
        raise
    finally:
        PENDING.reset(token)
    for temporary, path in pending:
        try:
            os.replace(temporary, path)
        except OSError as error:
            for left, _ in pending:
                left.unlink(missing_ok=True)
            raise RigcliError(f"cannot write {path}: {error.strerror or error}") from error


def leftover_temporaries(path: str | os.PathLike) -> list[Path]:
    """Temporary files `atomic_output` left beside `path` when its process was killed mid-write."""
    path = Path(path)
    return sorted(path.parent.glob(f".{glob.escape(path.name)}.*{TEMPORARY_SUFFIX}"))
