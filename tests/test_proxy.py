"""Large meshes rigged on a decimated proxy: the proxy, and the weights carried back from it."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from conftest import RIGGED, assert_rigcheck_passes, requires_rigcheck, requires_shared
from rigcli.export.glb import write_glb
from rigcli.io.gltf_rig import read_gltf_rig
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.pipeline import Rigger
from rigcli.preprocess import proxy
from rigcli.skinning.parts import connected_parts, weld


def artist_rig(name: str):
    mesh = load_mesh(RIGGED / f"{name}.obj")
    skeleton, weights = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    return mesh, skeleton, weights.toarray()


def subdivided(vertices, faces, weights, times):
    """The mesh split `times` times into four triangles each, weights interpolated along the edges:
    the original vertices come first, in their order."""
    for _ in range(times):
        vertices, faces, attributes = trimesh.remesh.subdivide(vertices, faces, vertex_attributes={"w": weights})
        weights = attributes["w"]
    return vertices, faces, weights


def floored(weights):
    """`weights` sparsified as carried weights are."""
    weights = np.where(weights < proxy.FLOOR * weights.max(axis=1, keepdims=True), 0.0, weights)
    return weights / weights.sum(axis=1, keepdims=True)


@requires_shared
@pytest.mark.parametrize("name", ["khronos_CesiumMan", "quaternius_Female_Casual", "assimp_Testwuson"])
def test_carried_weights_reproduce_the_proxys(name):
    # The artist's mesh is the proxy of its own subdivision, whose weights are then known exactly.
    mesh, _, weights = artist_rig(name)
    vertices, faces, expected = subdivided(mesh.vertices, mesh.faces, weights, 2)
    carried = proxy.carry_weights(mesh.vertices, mesh.faces, weights, vertices, faces)
    assert carried.shape == expected.shape
    assert np.allclose(carried.sum(axis=1), 1, atol=1e-5) and (carried >= 0).all()
    # Vertices that share their place (a UV seam) may carry different weights, and take one's.
    alone = np.bincount(weld(vertices)[1])[weld(vertices)[1]] == 1
    original = alone[: len(mesh.vertices)]
    assert np.abs(carried[: len(mesh.vertices)][original] - floored(weights)[original]).max() < 1e-4
    assert np.abs(carried[alone] - floored(expected)[alone]).sum(axis=1).mean() < 1e-3


@requires_shared
def test_a_flat_subdivided_mesh_decimates_to_its_budget_on_its_surface_and_parts():
    mesh, _, weights = artist_rig("quaternius_Female_Casual")
    vertices, faces, _ = subdivided(mesh.vertices, mesh.faces, weights, 3)
    proxy_vertices, proxy_faces = proxy.decimate(vertices, faces, 20_000)
    assert 19_000 <= len(proxy_faces) <= 20_000
    size = np.ptp(vertices, axis=0).max()
    # The subdivision's vertices are dense enough to stand for its surface.
    assert cKDTree(vertices).query(proxy_vertices)[0].max() < 0.01 * size
    welded, vertex_of = weld(vertices)
    parts = len(np.unique(connected_parts(vertex_of[faces], len(welded))))
    assert len(np.unique(connected_parts(proxy_faces, len(proxy_vertices)))) <= parts


def rigged_on_a_proxy(monkeypatch):
    """Female_Casual rigged to its artist's skeleton with the budget lowered to half its faces."""
    mesh, skeleton, _ = artist_rig("quaternius_Female_Casual")
    monkeypatch.setattr(proxy, "PROXY_FACES", len(mesh.faces) // 2)
    proxies = []
    decimate = proxy.decimate
    monkeypatch.setattr(proxy, "decimate", lambda *args: proxies.append(decimate(*args)) or proxies[-1])
    rig = Rigger().rig(mesh, skeleton)
    assert len(proxies) == 1 and len(proxies[0][1]) <= len(mesh.faces) // 2
    return mesh, skeleton, rig


@requires_shared
def test_a_mesh_over_the_budget_is_rigged_on_its_proxy_and_written_with_every_vertex_weighted(tmp_path, monkeypatch):
    mesh, skeleton, rig = rigged_on_a_proxy(monkeypatch)
    write_glb(tmp_path / "rig.glb", rig)
    written = read_gltf_rig(tmp_path / "rig.glb")
    assert np.allclose(written.mesh.vertices, mesh.vertices, atol=1e-5)
    weights = written.dense_weights()
    assert weights.shape == (len(mesh.vertices), len(skeleton))
    assert np.allclose(weights.sum(axis=1), 1, atol=1e-5)


@pytest.mark.slow
@requires_shared
@requires_rigcheck
def test_rigcheck_accepts_a_rig_made_on_a_proxy(tmp_path, monkeypatch):
    write_glb(tmp_path / "rig.glb", rigged_on_a_proxy(monkeypatch)[2])
    assert_rigcheck_passes(tmp_path / "rig.glb", tmp_path / "report.json")


@requires_shared
def test_a_vertex_takes_its_weights_from_its_own_part_not_the_one_beside_it():
    # A body in a garment that follows it 1% further out: every proxy triangle of the garment is
    # bound to one joint, the body's to another, and the proxy is coarse enough to cross between them.
    mesh, _, _ = artist_rig("khronos_CesiumMan")
    centre = mesh.vertices.mean(axis=0)
    garment = centre + 1.01 * (mesh.vertices - centre)
    vertices = np.concatenate([mesh.vertices, garment])
    faces = np.concatenate([mesh.faces, mesh.faces + len(mesh.vertices)])
    proxy_vertices, proxy_faces = proxy.decimate(vertices, faces, 1000)
    part = connected_parts(proxy_faces, len(proxy_vertices))
    outer = np.bincount(part, np.linalg.norm(proxy_vertices - centre, axis=1)) / np.bincount(part)
    proxy_weights = np.eye(2)[(part == np.argmax(outer)).astype(int)]
    carried = proxy.carry_weights(proxy_vertices, proxy_faces, proxy_weights, vertices, faces)
    on_garment = np.arange(len(vertices)) >= len(mesh.vertices)
    assert (carried[:, 1] == on_garment).all()
