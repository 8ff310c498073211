"""What the pipeline's stages derive from one mesh, made once and shared: the curve skeleton, the
skinning prior and the two models would otherwise each voxelize, remesh and sample it again."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.remesh import sdf_remesh, solid_voxels, voxel_frame
from rigcli.preprocess.sample import prepare_points
from rigcli.stages import stage


class Prepared:
    """One mesh's voxelized solid, SDF remesh and point samples, each made on first use and then
    kept. Voxels and samples are kept per resolution and per count and seed, so a stage that asks
    for its own gets exactly what it would have made itself."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices, self.faces = vertices, faces
        self.solids: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self.samples: dict[tuple[int, int], tuple[np.ndarray, UnitCube]] = {}

    @cached_property
    def cube(self) -> UnitCube:
        """The mesh's own unit cube (the point samples come in the remesh's)."""
        return UnitCube.fit(self.vertices)

    def solid(self, resolution: int) -> tuple[np.ndarray, np.ndarray, float]:
        """`solid_voxels` at `resolution` of the mesh moved into its unit `cube`, as the skinning
        prior voxelizes it: (occupancy, origin, pitch) in that cube."""
        if resolution not in self.solids:
            with stage("voxels"):
                self.solids[resolution] = solid_voxels(self.cube.apply(self.vertices), self.faces, resolution)
        return self.solids[resolution]

    def mesh_solid(self, resolution: int) -> tuple[np.ndarray, np.ndarray, float]:
        """The same voxels in the mesh's own frame, as the curve skeleton reads them: their origin and
        pitch as `solid_voxels` of the mesh gives them, to the last bit, which the curve skeleton's
        ties follow (mapping `solid`'s back from the cube is off by one)."""
        return self.solid(resolution)[0], *voxel_frame(self.vertices, resolution)

    @cached_property
    def remesh(self) -> tuple[np.ndarray, np.ndarray]:
        """`sdf_remesh` of the mesh: the watertight coarse surface the point clouds come from."""
        with stage("remesh"):
            return sdf_remesh(self.vertices, self.faces)

    def points(self, count: int, seed: int) -> tuple[np.ndarray, UnitCube]:
        """`prepare_points` of the mesh: `count` points with normals in the remesh's unit cube, and the cube."""
        if (count, seed) not in self.samples:
            remesh = self.remesh
            with stage("sampling"):
                self.samples[count, seed] = prepare_points(self.vertices, self.faces, count, seed, remesh)
        return self.samples[count, seed]
