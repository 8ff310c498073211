"""What the pipeline's stages derive from one mesh, made once and shared: the curve skeleton, the
skinning prior and the models would otherwise each decimate, voxelize, remesh and sample it again."""

from __future__ import annotations

import numpy as np

from rigcli.preprocess import proxy
from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.remesh import sdf_remesh, solid_voxels
from rigcli.preprocess.sample import prepare_points
from rigcli.rig import Mesh
from rigcli.stages import stage


class Prepared:
    """The mesh the stages work on, and its voxelized solid, SDF remesh and point samples, each made
    on first use and then kept (per resolution, and per count and seed), so a stage that asks for
    its own gets exactly what it would have made itself.

    A mesh of more than `proxy.PROXY_FACES` faces is worked on through its decimated proxy
    (`proxied`); its weights are carried back to every vertex of the mesh (`carry_back`)."""

    def __init__(self, mesh: Mesh) -> None:
        self.original = mesh
        self.proxied = len(mesh.faces) > proxy.PROXY_FACES
        if self.proxied:
            with stage("proxy"):
                vertices, faces = proxy.decimate(mesh.vertices, mesh.faces, proxy.PROXY_FACES)
            mesh = Mesh(vertices, faces, name=mesh.name, turn=mesh.turn)
        self.mesh = mesh
        self.solids: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self.samples: dict[tuple[int, int], tuple[np.ndarray, UnitCube]] = {}
        self.remeshed: tuple[np.ndarray, np.ndarray] | None = None

    def solid(self, resolution: int) -> tuple[np.ndarray, np.ndarray, float]:
        """`solid_voxels` of the mesh at `resolution`: (occupancy, origin, pitch) in its frame."""
        if resolution not in self.solids:
            with stage("voxels"):
                self.solids[resolution] = solid_voxels(self.mesh.vertices, self.mesh.faces, resolution)
        return self.solids[resolution]

    def remesh(self) -> tuple[np.ndarray, np.ndarray]:
        """`sdf_remesh` of the mesh: the watertight coarse surface the point clouds come from."""
        if self.remeshed is None:
            with stage("remesh"):
                self.remeshed = sdf_remesh(self.mesh.vertices, self.mesh.faces)
        return self.remeshed

    def points(self, count: int, seed: int) -> tuple[np.ndarray, UnitCube]:
        """`prepare_points` of the mesh: `count` points with normals in the remesh's unit cube, and the cube."""
        if (count, seed) not in self.samples:
            remesh = self.remesh()
            with stage("sampling"):
                self.samples[count, seed] = prepare_points(self.mesh.vertices, self.mesh.faces, count, seed, remesh)
        return self.samples[count, seed]

    def carry_back(self, weights: np.ndarray) -> np.ndarray:
        """`(V,J)` weights of the mesh the stages worked on, as weights of every vertex of the original."""
        if not self.proxied:
            return weights
        with stage("carrying weights"):
            return proxy.carry_weights(self.mesh.vertices, self.mesh.faces, weights,
                                       self.original.vertices, self.original.faces)
