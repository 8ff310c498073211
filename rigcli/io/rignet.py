"""RigNet's rig text format: `joints NAME x y z`, `root NAME`, `hier PARENT CHILD`, `skin V NAME w ...`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.sparse

from rigcli.errors import InputError, SkeletonError
from rigcli.io.atomic import atomic_output
from rigcli.rig import Skeleton

# The line kinds that hold names, with their word count: more words means a name with a space.
NAME_WORDS = {"joints": 5, "root": 2, "hier": 3}
# Weights at or below this are not written: a vertex lists the joints that move it.
SMALLEST_WEIGHT = 1e-6


def read_rignet(
    path: str | os.PathLike, vertex_count: int | None = None
) -> tuple[Skeleton, scipy.sparse.csr_matrix | None]:
    """The skeleton and, when the file has `skin` lines, sparse weights `(V,J)` with rows summing to 1.

    `vertex_count` fixes V (the mesh's vertex count); otherwise V is one past the largest skinned index.
    """
    path = Path(path)
    try:
        # utf-8-sig: a byte-order mark, as some Windows editors write, is not part of the first line
        lines = path.read_text(encoding="utf-8-sig", errors="replace").splitlines()
    except OSError as error:
        raise InputError(f"cannot read rig file {path}: {error.strerror or error}") from error

    positions: dict[str, list[float]] = {}
    roots: list[str] = []
    hier: list[tuple[str, str]] = []
    skin: list[tuple[int, str, float]] = []
    for number, line in enumerate(lines, 1):
        words = line.split()
        if not words:
            continue
        try:
            if words[0] == "joints" and len(words) == 5:
                if words[1] in positions:
                    raise ValueError(f"joint {words[1]!r} is defined twice")
                positions[words[1]] = [float(w) for w in words[2:5]]
            elif words[0] == "root" and len(words) == 2:
                roots.append(words[1])
            elif words[0] == "hier" and len(words) == 3:
                hier.append((words[1], words[2]))
            elif words[0] == "skin" and len(words) >= 4 and len(words) % 2 == 0:
                vertex = int(words[1])
                if vertex < 0:
                    raise ValueError("negative vertex index")
                skin.extend((vertex, name, float(w)) for name, w in zip(words[2::2], words[3::2]))
            elif len(words) > NAME_WORDS.get(words[0], len(words)):
                raise ValueError(f"{line.strip()[:60]!r}: joint names cannot contain spaces")
            else:
                raise ValueError(f"unexpected line {line.strip()[:60]!r}")
        except ValueError as error:
            raise InputError(f"{path}:{number}: malformed rig line: {error}") from None

    if not positions:
        raise InputError(f"{path}: no 'joints' lines, not a rig file")
    if len(roots) != 1:
        raise InputError(f"{path}: expected one 'root' line, found {len(roots)}")
    names = list(positions)
    index = {name: i for i, name in enumerate(names)}
    parents = np.full(len(names), -1, np.int64)
    try:
        for parent, child in hier:
            if parent not in index or child not in index:
                raise SkeletonError(f"'hier {parent} {child}' names a joint with no 'joints' line")
            if parents[index[child]] != -1:
                raise SkeletonError(f"joint {child!r} has two parents")
            parents[index[child]] = index[parent]
        if roots[0] not in index:
            raise SkeletonError(f"root {roots[0]!r} has no 'joints' line")
        if parents[index[roots[0]]] != -1:
            raise SkeletonError(f"root {roots[0]!r} has a parent")
        skeleton = Skeleton(np.array([positions[n] for n in names]), parents, names)
        check_spread(skeleton)
    except SkeletonError as error:
        raise InputError(f"{path}: invalid skeleton: {error}") from None

    if not skin:
        return skeleton, None
    rows = np.array([s[0] for s in skin], np.int64)
    unknown = {s[1] for s in skin} - set(index)
    if unknown:
        raise InputError(f"{path}: skin names unknown joint(s) {sorted(unknown)[:5]}")
    cols = np.array([index[s[1]] for s in skin], np.int64)
    values = np.array([s[2] for s in skin], np.float64)
    if not np.isfinite(values).all() or (values < 0).any():
        raise InputError(f"{path}: skin weights must be finite and non-negative")
    count = vertex_count if vertex_count is not None else int(rows.max()) + 1
    if rows.max() >= count:
        raise InputError(f"{path}: skin refers to vertex {rows.max()} but the mesh has {count}")
    weights = scipy.sparse.csr_matrix((values, (rows, cols)), shape=(count, len(names)))
    total = np.asarray(weights.sum(axis=1)).ravel()
    if (total <= 0).any():
        raise InputError(f"{path}: {int((total <= 0).sum())} vertices have no skin weights")
    return skeleton, scipy.sparse.diags(1.0 / total) @ weights


def check_spread(skeleton: Skeleton) -> None:
    """`SkeletonError` when most bones have zero length: joints that coincide, as when a small model
    was written with too few decimals. Artist skeletons have a few such bones, never most."""
    bones = skeleton.bones
    if not len(bones):
        return
    zero = int((skeleton.joints[bones[:, 0]] == skeleton.joints[bones[:, 1]]).all(axis=1).sum())
    if 2 * zero > len(bones):
        raise SkeletonError(
            f"{zero} of {len(bones)} bones have zero length (their joints coincide); "
            "was the file written with too few decimals for the model's size?"
        )


def write_rignet(
    path: str | os.PathLike,
    skeleton: Skeleton,
    weights: np.ndarray | scipy.sparse.spmatrix | None = None,
) -> None:
    """Write the skeleton (and weights above `SMALLEST_WEIGHT`) atomically in RigNet's format.

    Joint coordinates are written as the shortest decimals that read back to the same floats, so a
    model of any size round-trips exactly.
    """
    lines = [f"joints {name} " + " ".join(map(repr, map(float, joint)))
             for name, joint in zip(skeleton.names, skeleton.joints)]
    lines.append(f"root {skeleton.names[skeleton.root]}")
    lines += [f"hier {skeleton.names[p]} {skeleton.names[c]}" for p, c in skeleton.bones]
    if weights is not None:
        weights = scipy.sparse.csr_matrix(weights)
        for vertex in range(weights.shape[0]):
            start, end = weights.indptr[vertex], weights.indptr[vertex + 1]
            pairs = [
                f"{skeleton.names[j]} {w:.6f}"
                for j, w in zip(weights.indices[start:end], weights.data[start:end])
                if w > SMALLEST_WEIGHT
            ]
            lines.append(f"skin {vertex} " + " ".join(pairs))
    with atomic_output(path) as temporary:
        temporary.write_text("\n".join(lines) + "\n", encoding="utf-8")
