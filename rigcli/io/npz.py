"""MagicArticulate's Articulation-XL2.0 NPZ shards: `arr_0` is an object array of one dict per model.

Each dict holds `vertices (V,3)`, `faces (F,3)`, `normals (V,3)` (vertex normals), `joints (J,3)`,
`bones (B,2)` (parent, child), `root_index`, `uuid`, `joint_names`, `pc_w_norm (N,6)` (surface
points and normals, float16), and the skinning weights as COO triplets `skinning_weights_value`,
`skinning_weights_row`, `skinning_weights_col` with `skinning_weights_shape (V,J)`, and, when rigcli
knows it, the model's `category` (the released shards have none). MagicArticulate's
own save script spells the triplet keys `_rows`/`_cols`; both spellings are read.
The files are pickles: read only shards from a source you trust.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse

from rigcli.errors import InputError, SkeletonError
from rigcli.io.atomic import atomic_output
from rigcli.rig import Mesh, Rig, Skeleton


@dataclass
class Sample:
    """One model of a shard: its rig (sparse weights), its point cloud with normals (N,6) or None, its
    id, and its category ("" when the shard has none)."""

    rig: Rig
    points: np.ndarray | None
    uuid: str
    category: str = ""


def read_articulation_npz(path: str | os.PathLike) -> list[Sample]:
    """Every sample of the shard at `path`; `InputError` naming the sample if one is malformed."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=True) as archive:
            records = archive["arr_0"]
    except (OSError, ValueError, KeyError) as error:
        raise InputError(f"cannot read {path} as an Articulation-XL NPZ: {error}") from error
    return [sample_from_record(record, path, i) for i, record in enumerate(np.atleast_1d(records))]


def sample_from_record(record: dict, path: Path, index: int) -> Sample:
    uuid = str(record.get("uuid", index)) if isinstance(record, dict) else str(index)
    try:
        if not isinstance(record, dict):
            raise ValueError(f"expected a dict, got {type(record).__name__}")
        mesh = Mesh.from_arrays(record["vertices"], np.asarray(record["faces"]).reshape(-1, 3), name=uuid)
        names = [str(n) for n in record["joint_names"]]
        skeleton = Skeleton.from_bones(record["joints"], record["bones"], int(record["root_index"]), names)
        rows = record.get("skinning_weights_row", record.get("skinning_weights_rows"))
        cols = record.get("skinning_weights_col", record.get("skinning_weights_cols"))
        weights = scipy.sparse.csr_matrix(
            (record["skinning_weights_value"], (rows, cols)), shape=tuple(record["skinning_weights_shape"])
        )
        total = np.asarray(weights.sum(axis=1)).ravel()
        if (total <= 0).any():
            raise ValueError(f"{int((total <= 0).sum())} vertices have no skinning weight")
        rig = Rig(mesh, skeleton, scipy.sparse.diags(1.0 / total) @ weights)
        points = record.get("pc_w_norm")
    except (KeyError, ValueError, TypeError, IndexError, SkeletonError) as error:
        raise InputError(f"{path}: sample {index} ({uuid}) is malformed: {error}") from None
    points = None if points is None else np.asarray(points, np.float32)
    return Sample(rig, points, uuid, str(record.get("category", "")))


def write_articulation_npz(path: str | os.PathLike, samples: list[Sample]) -> None:
    """Write `samples` atomically in the released layout (row/col spelling, float16 point clouds)."""
    records = np.empty(len(samples), dtype=object)
    records[:] = [record_from_sample(sample) for sample in samples]
    with atomic_output(path) as temporary, open(temporary, "wb") as file:
        np.savez_compressed(file, records)


def record_from_sample(sample: Sample) -> dict:
    rig = sample.rig
    weights = scipy.sparse.coo_matrix(rig.weights)
    record = {
        "vertices": np.asarray(rig.mesh.vertices, np.float64),
        "faces": np.asarray(rig.mesh.faces, np.int64),
        "normals": np.asarray(rig.mesh.to_trimesh().vertex_normals, np.float64),
        "joints": rig.skeleton.joints,
        "bones": rig.skeleton.bones,
        "root_index": rig.skeleton.root,
        "uuid": sample.uuid,
        "joint_names": list(rig.skeleton.names),
        "skinning_weights_value": weights.data,
        "skinning_weights_row": weights.row.astype(np.int64),
        "skinning_weights_col": weights.col.astype(np.int64),
        "skinning_weights_shape": weights.shape,
    }
    if sample.category:
        record["category"] = sample.category
    if sample.points is not None:
        record["pc_w_norm"] = np.asarray(sample.points, np.float16)
    return record
