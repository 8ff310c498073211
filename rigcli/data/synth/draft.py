"""What a category generator hands back, and how a draft becomes a finished rigged sample."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from rigcli.data.synth.body import Capsule, Shape, body_mesh, shape_weights
from rigcli.rig import Mesh, Rig, Skeleton

# The marching-cubes grid spans the model's largest extent in about this many voxels: ~5-20k vertices.
VOXELS_ACROSS = 96


class SkeletonBuilder:
    """Joints added one at a time, each with the body radius around it; bones get capsules."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.parents: list[int] = []
        self.positions: list[np.ndarray] = []
        self.radii: list[float] = []

    def add(self, name: str, parent: int | None, position, radius: float) -> int:
        """Add a joint; returns its index. `parent` None makes it the root."""
        if name in self.names:
            raise ValueError(f"joint {name!r} added twice")
        self.names.append(name)
        self.parents.append(-1 if parent is None else parent)
        self.positions.append(np.asarray(position, np.float64))
        self.radii.append(float(radius))
        return len(self.names) - 1

    def chain(self, name: str, parent: int, positions, radii) -> list[int]:
        """Joints `name1, name2, ...` each the child of the previous, the first a child of `parent`."""
        joints = []
        for i, (position, radius) in enumerate(zip(positions, np.broadcast_to(radii, len(positions)))):
            parent = self.add(f"{name}{i + 1}", parent, position, radius)
            joints.append(parent)
        return joints

    def skeleton(self) -> Skeleton:
        return Skeleton(np.array(self.positions), np.array(self.parents), self.names)

    def capsules(self, skip: frozenset[int] = frozenset()) -> list[Capsule]:
        """A capsule along every bone, owned by its parent joint; bones into `skip` joints get none."""
        return [
            Capsule(parent, self.positions[parent], self.positions[child], self.radii[parent], self.radii[child])
            for child, parent in enumerate(self.parents)
            if parent >= 0 and child not in skip
        ]


@dataclass
class Draft:
    """A category generator's output: a skeleton and the shapes of the body, each owned by a joint.

    `blend` is how far shapes melt into each other (and so how wide weights blend at a joint).
    """

    skeleton: Skeleton
    shapes: list[Shape]
    category: str
    blend: float
    tags: list[str] = field(default_factory=list)


@dataclass
class SynthSample:
    """A finished procedural model: a rig with exact weights and the labels it was made under."""

    rig: Rig
    category: str
    tags: list[str]
    seed: int


def finish(draft: Draft, rng: np.random.Generator, seed: int, upright: float = 0.85) -> SynthSample:
    """Mesh the draft, weight it, and place it at a random scale, offset and orientation.

    Most samples only turn about the vertical (Y) axis, as user models arrive upright; the rest
    get an arbitrary orientation, as many Objaverse models do.
    """
    lows, highs = zip(*(shape.bounds() for shape in draft.shapes))
    extent = float((np.max(highs, axis=0) - np.min(lows, axis=0)).max())
    vertices, faces = body_mesh(draft.shapes, voxel=extent / VOXELS_ACROSS, blend=draft.blend)
    weights = shape_weights(vertices, draft.shapes, len(draft.skeleton), falloff=draft.blend)

    if rng.random() < upright:
        rotation = Rotation.from_euler("y", rng.uniform(0, 360), degrees=True)
    else:
        rotation = Rotation.random(random_state=rng)
    scale = float(np.exp(rng.uniform(np.log(0.3), np.log(3.0))))
    offset = rng.normal(scale=0.2 * scale * extent, size=3)
    matrix = rotation.as_matrix() * scale
    skeleton = draft.skeleton
    placed = Skeleton(skeleton.joints @ matrix.T + offset, skeleton.parents, skeleton.names)
    mesh = Mesh.from_arrays(vertices @ matrix.T + offset, faces, name=f"{draft.category}_{seed}")
    return SynthSample(Rig(mesh, placed, weights), draft.category, draft.tags, seed)
