"""Rigged outputs by file name: `.glb`, `.gltf`, `.fbx` or RigNet's `_rig.txt`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.sparse

from rigcli.errors import RigcliError
from rigcli.export.glb import write_glb
from rigcli.io.atomic import check_writable
from rigcli.io.rignet import write_rignet
from rigcli.rig import Rig, top_k_weights

# Each format by name, as the suffix that picks its writer.
FORMATS = {"glb": ".glb", "gltf": ".gltf", "fbx": ".fbx", "rignet": "_rig.txt"}
SUFFIXES = tuple(FORMATS.values())
GLTF = (".glb", ".gltf")
ANIMATED = (*GLTF, ".fbx")  # the formats that carry the demo clip


def check_output(path: str | os.PathLike) -> Path:
    """`path` when a rig can be written there; `RigcliError` for an unknown suffix or an unwritable place."""
    if not Path(path).name.lower().endswith(SUFFIXES):
        raise RigcliError(f"output {path} must end in one of {', '.join(SUFFIXES)}")
    return check_writable(path)


def write_rig(path: str | os.PathLike, rig: Rig, *, max_influences: int = 4, demo_animation: bool = False) -> None:
    """Write `rig` atomically in the format `path` ends in, each vertex keeping its `max_influences`
    strongest joints; `demo_animation` adds the demo clip to glTF and FBX outputs."""
    name = check_output(path).name.lower()
    if name.endswith(GLTF):
        write_glb(path, rig, max_influences, demo_animation)
    elif name.endswith(".fbx"):
        from rigcli.export.fbx import write_fbx  # on use: glTF and RigNet outputs need no FBX encoder

        write_fbx(path, rig, max_influences, demo_animation)
    else:
        write_rignet(path, rig.skeleton, strongest(rig.dense_weights(), max_influences))


def strongest(weights: np.ndarray, count: int) -> scipy.sparse.csr_matrix:
    """`(V,J)` weights with each row's `count` strongest kept, renormalized, and the rest zero."""
    index, top = top_k_weights(weights, count)
    rows = np.repeat(np.arange(len(index)), index.shape[1])
    return scipy.sparse.csr_matrix((top.ravel(), (rows, index.ravel())), shape=weights.shape)
