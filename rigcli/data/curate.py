"""The paper's curation of artist rigs, plus the sanity checks a training set needs.

A rig is dropped when it has non-finite or negative values, a single bone (the paper keeps 2 to 100
bones, so 3 to 101 joints), over 100 bones, a vertex no joint moves, or a weight row off 1 by more
than `ROW_TOLERANCE` (rows within it are renormalized: float32 and quantized exports round).
Duplicates (the paper matches skeleton and mesh) are rigs with the same joint and vertex counts
whose fingerprints agree within `DUPLICATE_TOLERANCE`: the joints' coordinates sorted per axis
(independent of joint order and continuous under small changes) and the mesh's first and second
moments, all in the rig's own unit cube, so a re-export at another scale or offset still matches.
A copy turned to another orientation is not caught, nor is a re-meshed one; pose-augmented copies
differ by design. The first of a group of duplicates is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Rig

MIN_BONES = 2
MAX_BONES = 100
ROW_TOLERANCE = 1e-3
# Rows nearer 1 than this are float rounding (a reader's own renormalization), left as they are.
ROUNDING = 1e-6
# In unit-cube coordinates: a thousandth of the model's size, far under any real difference.
DUPLICATE_TOLERANCE = 1e-3


class Rejected(Exception):
    """A rig curation drops; `reason` is one of a few fixed phrases, to count them by."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def clean_rig(rig: Rig) -> tuple[Rig, bool]:
    """The rig with weight rows summing to 1 and whether they had to be renormalized; `Rejected` if unusable."""
    weights = scipy.sparse.csr_matrix(rig.weights, dtype=np.float64)
    bones = len(rig.skeleton) - 1
    if not (np.isfinite(rig.mesh.vertices).all() and np.isfinite(weights.data).all()):
        raise Rejected("non-finite values")
    if bones < MIN_BONES:
        raise Rejected("single bone")
    if bones > MAX_BONES:
        raise Rejected(f"over {MAX_BONES} bones")
    if (weights.data < 0).any():
        raise Rejected("negative weights")
    totals = np.asarray(weights.sum(axis=1)).ravel()
    if (totals <= 0).any():
        raise Rejected("vertices without weights")
    error = np.abs(totals - 1.0).max()
    if error > ROW_TOLERANCE:
        raise Rejected("weights do not sum to 1")
    if error <= ROUNDING:
        return rig, False
    return Rig(rig.mesh, rig.skeleton, scipy.sparse.diags(1.0 / totals) @ weights), True


def fingerprint(rig: Rig) -> tuple[tuple[int, int], np.ndarray]:
    """(joint count, vertex count) and a vector that near-identical rigs share; see the module docstring."""
    cube = UnitCube.fit(rig.mesh.vertices)
    vertices = cube.apply(rig.mesh.vertices)
    joints = np.sort(cube.apply(rig.skeleton.joints), axis=0)
    moments = np.concatenate([vertices.mean(axis=0), np.cov(vertices.T)[np.triu_indices(3)]])
    return (len(rig.skeleton), len(vertices)), np.concatenate([joints.ravel(), moments])


@dataclass
class Curation:
    """Curation's running record: names dropped by reason, rigs renormalized, fingerprints seen."""

    dropped: dict[str, list[str]] = field(default_factory=dict)
    renormalized: list[str] = field(default_factory=list)
    seen: dict[tuple[int, int], list[tuple[str, np.ndarray]]] = field(default_factory=dict)

    def drop(self, name: str, reason: str) -> None:
        self.dropped.setdefault(reason, []).append(name)

    def admit(self, name: str, fingerprint: tuple[tuple[int, int], np.ndarray], renormalized: bool) -> bool:
        """Whether a rig that passed `clean_rig` is kept: False (and recorded) if it duplicates an earlier one."""
        key, vector = fingerprint
        for other, seen_vector in self.seen.get(key, []):
            if np.abs(seen_vector - vector).max() <= DUPLICATE_TOLERANCE:
                self.drop(f"{name} (of {other})", "duplicate")
                return False
        self.seen.setdefault(key, []).append((name, vector))
        if renormalized:
            self.renormalized.append(name)
        return True

    def counts(self) -> dict[str, int]:
        return {reason: len(names) for reason, names in sorted(self.dropped.items())}

