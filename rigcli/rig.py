"""The three nouns of rigging: a Mesh, a Skeleton that articulates it, and a Rig that binds them."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse
import trimesh

from rigcli.errors import SkeletonError


@dataclass
class Mesh:
    """A triangle mesh in the input's own frame and units.

    `vertices` and `faces` are the whole model; `parts` are the same vertices split back into the
    geometries the file had, each a `trimesh.Trimesh` with its UVs and material, so a writer can keep
    them. Invariant: `vertices` is the concatenation of the parts' vertices, `faces` of their faces
    offset by the vertices before them. `turn` is the rotation that took the input file's frame to
    this mesh's, so outputs that index the file's vertices can be written back in its frame.
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: list[trimesh.Trimesh] = field(default_factory=list)
    name: str = "mesh"
    turn: np.ndarray = field(default_factory=lambda: np.eye(3))

    @classmethod
    def from_parts(cls, parts: list[trimesh.Trimesh], name: str = "mesh") -> Mesh:
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
        vertices = np.concatenate([np.asarray(p.vertices, np.float64) for p in parts])
        faces = np.concatenate([np.asarray(p.faces, np.int64) + o for p, o in zip(parts, offsets)])
        return cls(vertices, faces, list(parts), name)

    @classmethod
    def from_arrays(cls, vertices: np.ndarray, faces: np.ndarray, name: str = "mesh") -> Mesh:
        part = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
        return cls.from_parts([part], name)

    def part_slices(self) -> list[slice]:
        """The vertex range of each part inside `vertices`."""
        offsets = np.cumsum([0] + [len(p.vertices) for p in self.parts])
        return [slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:])]

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def rotated(self, rotation: np.ndarray) -> Mesh:
        """The mesh turned by `rotation` `(3,3)` about the origin: the same vertices in the same
        order, its parts' normals turned with them."""
        transform = np.eye(4)
        transform[:3, :3] = rotation
        parts = [part.copy() for part in self.parts]
        for part in parts:
            part.apply_transform(transform)
        turned = Mesh.from_parts(parts, self.name)
        turned.turn = rotation @ self.turn
        return turned


@dataclass(frozen=True)
class Skeleton:
    """Joints `(J,3)` and a parent index per joint (-1 for the single root); bones point parent -> child."""

    joints: np.ndarray
    parents: np.ndarray
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        joints = np.asarray(self.joints, np.float64)
        parents = np.asarray(self.parents, np.int64)
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        validate(joints, parents, self.names)

    @classmethod
    def from_bones(
        cls,
        joints: np.ndarray,
        bones: np.ndarray,
        root: int,
        names: list[str] | tuple[str, ...] | None = None,
    ) -> Skeleton:
        """Build from undirected bones `(B,2)`, orienting each bone away from `root`."""
        joints = np.asarray(joints, np.float64)
        names = tuple(names) if names is not None else default_names(len(joints))
        return cls(joints, bones_to_parents(len(joints), bones, root), names)

    @property
    def bones(self) -> np.ndarray:
        """`(B,2)` pairs of (parent, child) joint indices, in joint order of the child."""
        return parents_to_bones(self.parents)

    @property
    def root(self) -> int:
        return int(np.flatnonzero(self.parents < 0)[0])

    def __len__(self) -> int:
        return len(self.joints)

    def children(self, joint: int) -> np.ndarray:
        return np.flatnonzero(self.parents == joint)

    def topological_order(self) -> np.ndarray:
        """Joint indices, every parent before its children (breadth first from the root)."""
        return breadth_first(self.parents)

    def transformed(self, scale: float, offset: np.ndarray) -> Skeleton:
        """The same skeleton with joints mapped to `joints * scale + offset`."""
        return Skeleton(self.joints * scale + np.asarray(offset, np.float64), self.parents, self.names)

    def rotated(self, rotation: np.ndarray) -> Skeleton:
        """The same skeleton turned by `rotation` `(3,3)` about the origin."""
        return Skeleton(self.joints @ np.asarray(rotation, np.float64).T, self.parents, self.names)


def default_names(count: int) -> tuple[str, ...]:
    return tuple(f"joint{i}" for i in range(count))


def validate(joints: np.ndarray, parents: np.ndarray, names: tuple[str, ...]) -> None:
    """Raise `SkeletonError` unless this is one tree: one root, no cycles, every joint reachable."""
    if joints.ndim != 2 or joints.shape[1] != 3 or len(joints) == 0:
        raise SkeletonError(f"joints must be a non-empty (J,3) array, got shape {joints.shape}")
    if not np.isfinite(joints).all():
        raise SkeletonError("joint positions contain NaN or infinity")
    if parents.shape != (len(joints),):
        raise SkeletonError(f"expected {len(joints)} parent indices, got shape {parents.shape}")
    if len(names) != len(joints):
        raise SkeletonError(f"expected {len(joints)} joint names, got {len(names)}")
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise SkeletonError(f"joint name {duplicate!r} is used more than once")
    if ((parents < -1) | (parents >= len(joints))).any():
        raise SkeletonError("a parent index is out of range")
    roots = np.flatnonzero(parents < 0)
    if len(roots) != 1:
        raise SkeletonError(f"a skeleton needs exactly one root, found {len(roots)}")
    reached = breadth_first(parents)
    if len(reached) != len(joints):
        lost = sorted(set(range(len(joints))) - set(reached.tolist()))
        raise SkeletonError(
            f"joints {[names[i] for i in lost[:5]]} are not reachable from the root (a cycle?)"
        )


def breadth_first(parents: np.ndarray) -> np.ndarray:
    """Joints reachable from the root(s), in breadth-first order."""
    children: dict[int, list[int]] = {}
    for child, parent in enumerate(parents.tolist()):
        children.setdefault(parent, []).append(child)
    order, queue = [], deque(children.get(-1, []))
    while queue:
        joint = queue.popleft()
        order.append(joint)
        queue.extend(children.get(joint, []))
    return np.asarray(order, np.int64)


def bones_to_parents(count: int, bones: np.ndarray, root: int) -> np.ndarray:
    """Parent index per joint from undirected bones; raises `SkeletonError` unless they form a tree."""
    bones = np.asarray(bones, np.int64).reshape(-1, 2)
    if not 0 <= root < count:
        raise SkeletonError(f"root index {root} is out of range for {count} joints")
    if ((bones < 0) | (bones >= count)).any():
        raise SkeletonError("a bone refers to a joint that does not exist")
    if len(bones) != count - 1:
        raise SkeletonError(f"a tree of {count} joints has {count - 1} bones, got {len(bones)}")
    neighbours: list[list[int]] = [[] for _ in range(count)]
    for a, b in bones.tolist():
        neighbours[a].append(b)
        neighbours[b].append(a)
    parents = np.full(count, -2, np.int64)
    parents[root] = -1
    queue = deque([root])
    while queue:
        joint = queue.popleft()
        for other in neighbours[joint]:
            if parents[other] == -2:
                parents[other] = joint
                queue.append(other)
    if (parents == -2).any():
        raise SkeletonError("the bones do not connect every joint to the root")
    return parents


def parents_to_bones(parents: np.ndarray) -> np.ndarray:
    """`(B,2)` (parent, child) pairs, in the order of the child joints."""
    parents = np.asarray(parents, np.int64)
    child = np.flatnonzero(parents >= 0)
    return np.stack([parents[child], child], axis=1).reshape(-1, 2)


@dataclass
class Rig:
    """A mesh bound to a skeleton: `weights[v, j]` is joint j's influence on vertex v; rows sum to 1."""

    mesh: Mesh
    skeleton: Skeleton
    weights: np.ndarray | scipy.sparse.spmatrix

    def __post_init__(self) -> None:
        expected = (len(self.mesh.vertices), len(self.skeleton))
        if self.weights.shape != expected:
            raise ValueError(f"weights must have shape {expected}, got {self.weights.shape}")

    def dense_weights(self) -> np.ndarray:
        if scipy.sparse.issparse(self.weights):
            return np.asarray(self.weights.toarray(), np.float64)
        return np.asarray(self.weights, np.float64)


def top_k_weights(weights: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Keep each vertex's `k` strongest influences, renormalized: (indices (V,k), weights (V,k)).

    Vertices with fewer than k influences get zero weights on their remaining slots.
    """
    weights = np.asarray(weights, np.float64)
    k = min(k, weights.shape[1])
    index = np.argsort(-weights, axis=1, kind="stable")[:, :k]
    top = np.take_along_axis(weights, index, axis=1).clip(min=0.0)
    total = top.sum(axis=1, keepdims=True)
    if (total <= 0).any():
        raise ValueError(f"{int((total <= 0).sum())} vertices have no positive weight")
    return index, top / total

