"""Rigged outputs by file name: `.glb`, `.gltf`, `.fbx` or RigNet's `_rig.txt`."""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import scipy.sparse

from rigcli.choices import SUFFIXES
from rigcli.errors import InputError, RigcliError
from rigcli.export.animation import Clip
from rigcli.export.fbx_binary import FOOTER_MAGIC, HEADER
from rigcli.export.glb import write_glb
from rigcli.io.atomic import check_writable
from rigcli.io.rignet import read_rignet, write_rignet
from rigcli.rig import Rig, top_k_weights

GLTF = (".glb", ".gltf")
ANIMATED = (*GLTF, ".fbx")  # the formats that carry a clip: the demo, or a --motion capture


def check_output(path: str | os.PathLike) -> Path:
    """`path` when a rig can be written there; `RigcliError` for an unknown suffix or an unwritable place."""
    if not Path(path).name.lower().endswith(SUFFIXES):
        raise RigcliError(f"output {path} must end in one of {', '.join(SUFFIXES)}")
    return check_writable(path)


def write_rig(
    path: str | os.PathLike, rig: Rig, *, max_influences: int = 4, demo_animation: bool = False,
    motion: Clip | None = None,
) -> None:
    """Write `rig` atomically in the format `path` ends in, each vertex keeping its `max_influences`
    strongest joints; `demo_animation` adds the demo clip to glTF and FBX outputs, `motion` that clip."""
    name = check_output(path).name.lower()
    if name.endswith(GLTF):
        write_glb(path, rig, max_influences, demo_animation, motion)
    elif name.endswith(".fbx"):
        from rigcli.export.fbx import write_fbx  # on use: glTF and RigNet outputs need no FBX encoder

        write_fbx(path, rig, max_influences, demo_animation, motion)
    else:
        # RigNet text indexes the input file's vertices, so it is written in the input's frame.
        write_rignet(path, rig.skeleton.rotated(rig.mesh.turn.T), strongest(rig.dense_weights(), max_influences))


def is_whole(path: str | os.PathLike) -> bool:
    """Whether `path` holds a whole rig file of the format its name ends in: a cheap look at the
    GLB or FBX header and end, the glTF JSON, or the rig text's lines; never an exception."""
    path = Path(path)
    name = path.name.lower()
    try:
        with path.open("rb") as stream:
            head = stream.read(len(HEADER))
            size = stream.seek(0, os.SEEK_END)
            stream.seek(max(0, size - len(FOOTER_MAGIC)))
            tail = stream.read()
        if name.endswith(".glb"):
            magic, version, length = struct.unpack("<4sII", head[:12])
            return magic == b"glTF" and version == 2 and length == size
        if name.endswith(".fbx"):
            return head == HEADER and tail == FOOTER_MAGIC
        if name.endswith(".gltf"):
            document = json.loads(path.read_text(encoding="utf-8"))
            return isinstance(document, dict) and "asset" in document
        return len(read_rignet(path)[0]) > 0
    except (OSError, struct.error, ValueError, TypeError, InputError):
        return False


def strongest(weights: np.ndarray, count: int) -> scipy.sparse.csr_matrix:
    """`(V,J)` weights with each row's `count` strongest kept, renormalized, and the rest zero."""
    index, top = top_k_weights(weights, count)
    rows = np.repeat(np.arange(len(index)), index.shape[1])
    return scipy.sparse.csr_matrix((top.ravel(), (rows, index.ravel())), shape=weights.shape)
