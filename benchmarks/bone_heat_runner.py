"""Blender's bone heat from rigcli's Python: benchmarks/bone_heat.py in a child process with bpy.

bpy is a benchmark extra (`pip install .[bench]`, CPython 3.11 only), never a dependency of rigcli;
by default the child is rigcheck's Python, which has it.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rigcli.rig import Skeleton

SCRIPT = Path(__file__).with_name("bone_heat.py")
# rigcheck's Python with bpy, as tests/test_fbx.py finds it
RIGCHECK_HOME = Path(os.environ.get("RIGCHECK_HOME", Path.home() / ".cache" / "rigcheck"))
RIGCHECK_PYTHON = RIGCHECK_HOME / ".venv" / "bin" / "python"


@dataclass
class BoneHeat:
    """Bone heat's weights `(V,J)` (unweighted rows all zero), their count, and the parenting's cost."""

    weights: np.ndarray
    unweighted: int
    seconds: float
    mib: float


def add_bone_heat_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bpy-python", help="a Python that imports bpy (default: rigcheck's, else this one "
                                             "if it has bpy, else bone heat is skipped); 'none' skips it")
    parser.add_argument("--bone-heat-scale", type=float, default=1.0,
                        help="scale the mesh by this for Blender (bone heat fails on small dense meshes; "
                             "scaling up is the usual workaround)")


def bpy_python(choice: str | None) -> str | None:
    """The Python to run bone heat under, or None (with a note on stdout) when there is none."""
    if choice == "none":
        return None
    if choice:
        return choice
    if RIGCHECK_PYTHON.is_file():
        return str(RIGCHECK_PYTHON)
    if importlib.util.find_spec("bpy"):
        return sys.executable
    print("bone heat skipped: no Python with bpy (pip install .[bench] under CPython 3.11, or --bpy-python)")
    return None


def bone_heat(
    vertices: np.ndarray, faces: np.ndarray, skeleton: Skeleton, python: str, scale: float = 1.0
) -> BoneHeat:
    """Blender's Automatic Weights for the mesh on `skeleton`, one vertex group per joint.

    Blender sees the mesh and skeleton times `scale`: bone heat depends on the units (whether it finds
    a solution does), so 1 is what a user importing the file gets.
    """
    with tempfile.TemporaryDirectory() as folder:
        source, target = Path(folder) / "in.npz", Path(folder) / "out.npz"
        np.savez(source, vertices=vertices * scale, faces=faces, joints=skeleton.joints * scale,
                 parents=skeleton.parents)
        done = subprocess.run([python, str(SCRIPT), str(source), str(target)], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"bone heat failed under {python}:\n{done.stdout}{done.stderr}")
        result = np.load(target)
        return BoneHeat(result["weights"], int(result["unweighted"]), float(result["seconds"]),
                        float(result["mib"]))
