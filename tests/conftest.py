"""Shared fixtures: the development data in ../shared, skipped cleanly when it is absent."""

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
RIGGED = SHARED / "data" / "rigged"
TRAIN = SHARED / "data" / "train"
UNRIGGED = SHARED / "data" / "unrigged"
RIGCHECK = SHARED / "tools" / "rigcheck" / "check.sh"

requires_shared = pytest.mark.skipif(not RIGGED.is_dir(), reason="../shared data is not present")


def rigged_models() -> list[str]:
    """Names of the development models that have an OBJ and a rig file."""
    if not RIGGED.is_dir():
        return []
    return sorted(p.name[: -len("_rig.txt")] for p in RIGGED.glob("*_rig.txt"))
