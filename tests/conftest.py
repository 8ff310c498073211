"""Shared fixtures: the development data in ../shared, skipped cleanly when it is absent."""

import shutil
import subprocess
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
RIGGED = SHARED / "data" / "rigged"
TRAIN = SHARED / "data" / "train"
UNRIGGED = SHARED / "data" / "unrigged"
RIGCHECK = SHARED / "tools" / "rigcheck" / "check.sh"

requires_shared = pytest.mark.skipif(not RIGGED.is_dir(), reason="../shared data is not present")
requires_rigcheck = pytest.mark.skipif(
    not RIGCHECK.is_file() or shutil.which("node") is None, reason="rigcheck (and node) are not present"
)


def fit_briefly(model, objective, batch, steps: int, lr: float) -> float:
    """Train `model` a few steps on `batch(generator, 4)` draws, for tests that a head can learn a
    marked signal; the last loss."""
    import torch  # on use: most tests never train

    optimizer = torch.optim.AdamW(model.parameters(), lr)
    for step in range(steps):
        loss = objective(model, batch(torch.Generator().manual_seed(step), 4))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return loss.item()


def assert_rigcheck_passes(path: Path, report: Path) -> str:
    """Run the real consumers (validator, three.js, Blender) on a rigged file; their summary lines."""
    result = subprocess.run(["bash", str(RIGCHECK), str(path), str(report)], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def rigged_models() -> list[str]:
    """Names of the development models that have an OBJ and a rig file."""
    if not RIGGED.is_dir():
        return []
    return sorted(p.name[: -len("_rig.txt")] for p in RIGGED.glob("*_rig.txt"))
