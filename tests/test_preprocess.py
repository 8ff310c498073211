import numpy as np
import open3d as o3d
import pytest
import trimesh

from conftest import RIGGED, requires_shared
from rigcli.errors import InputError
from rigcli.preprocess import UnitCube, prepare_points, sample_surface_points, sdf_remesh, solid_voxels
from rigcli.preprocess.remesh import BAND, LEVEL, RESOLUTION, truncated_distance
from rigcli.rig import Skeleton

BOX = np.array([1.0, 0.6, 0.4])

def surface_distance(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.float32(mesh.vertices)), o3d.core.Tensor(np.uint32(mesh.faces)))
    return scene.compute_distance(o3d.core.Tensor(np.float32(points))).numpy()


def voxel(mesh: trimesh.Trimesh) -> float:
    """The remesh's default voxel size for this mesh."""
    return float(np.ptp(mesh.vertices, axis=0).max()) / RESOLUTION


def remeshed(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(*sdf_remesh(mesh.vertices, mesh.faces), process=False)


def cracked_box() -> trimesh.Trimesh:
    """A box whose six sides are separate, each shrunk a little so that cracks run along every edge."""
    box = trimesh.creation.box(BOX)
    triangles = box.triangles.copy()
    for normal in np.vstack([np.eye(3), -np.eye(3)]):
        side = (box.face_normals @ normal) > 0.5
        centre = triangles[side].reshape(-1, 3).mean(axis=0)
        triangles[side] = centre + (triangles[side] - centre) * 0.99
    return trimesh.Trimesh(**trimesh.triangles.to_kwargs(triangles), process=False)


def test_unit_cube_round_trip_and_bounds():
    points = np.random.default_rng(0).normal(size=(500, 3)) * [30.0, 2.0, 0.5] + [100.0, -7.0, 3.0]
    cube = UnitCube.fit(points)
    unit = cube.apply(points)
    assert np.allclose(unit.min(axis=0), -unit.max(axis=0))
    assert np.ptp(unit, axis=0).max() == pytest.approx(1.0)
    assert np.abs(unit).max() == pytest.approx(0.5)
    np.testing.assert_allclose(cube.invert(unit), points, atol=1e-9)

    skeleton = Skeleton(points[:4], np.array([-1, 0, 1, 1]), ("a", "b", "c", "d"))
    np.testing.assert_allclose(cube.apply_skeleton(skeleton).joints, unit[:4])


def test_unit_cube_rejects_a_point():
    with pytest.raises(InputError):
        UnitCube.fit(np.ones((5, 3)))


def test_remesh_closes_a_cracked_box():
    box = cracked_box()
    assert not box.is_watertight
    coarse = remeshed(box)
    assert coarse.is_watertight and coarse.body_count == 1
    offset = LEVEL * voxel(box)
    np.testing.assert_allclose(coarse.bounds, box.bounds + [[-offset] * 3, [offset] * 3], atol=0.2 * offset)
    # Steiner's formula for the box grown by a ball of radius `offset`.
    a, b, c = BOX
    area, edges = 2 * (a * b + b * c + c * a), 4 * (a + b + c)
    expected = a * b * c + area * offset + np.pi / 4 * edges * offset**2 + 4 / 3 * np.pi * offset**3
    assert coarse.volume == pytest.approx(expected, rel=0.01)


def test_remesh_unites_overlapping_spheres():
    spheres = [trimesh.creation.icosphere(4, radius=0.5).apply_translation([x, 0, 0]) for x in (0.0, 0.6)]
    both = trimesh.util.concatenate(spheres)
    coarse = remeshed(both)
    assert coarse.is_watertight and coarse.body_count == 1
    offset = LEVEL * voxel(both)
    # Distance to the union's surface from outside it is the smaller distance to either sphere.
    to_union = np.min([np.linalg.norm(coarse.vertices - s.centroid, axis=1) - 0.5 for s in spheres], axis=0)
    np.testing.assert_allclose(to_union, offset, atol=0.5 * voxel(both))
    # Each sphere's vertices outside the other sphere are on the union's surface.
    on_union = [a.vertices[np.linalg.norm(a.vertices - b.centroid, axis=1) > 0.5] for a, b in
                zip(spheres, spheres[::-1])]
    assert surface_distance(np.concatenate(on_union), coarse).max() < 2 * voxel(both)


def test_remesh_drops_inner_and_duplicate_shells():
    outer = trimesh.creation.icosphere(4, radius=0.5)
    inner = trimesh.creation.icosphere(3, radius=0.25)
    layered = trimesh.util.concatenate([outer, outer.copy(), inner])
    coarse = remeshed(layered)
    assert coarse.is_watertight and coarse.body_count == 1
    radius = 0.5 + LEVEL * voxel(layered)
    assert coarse.volume == pytest.approx(4 / 3 * np.pi * radius**3, rel=0.01)
    assert np.linalg.norm(coarse.vertices, axis=1).min() > 0.5


def test_remesh_rejects_a_mesh_without_faces():
    with pytest.raises(InputError):
        sdf_remesh(np.eye(3), np.zeros((0, 3), np.int64))


@pytest.mark.slow
@requires_shared
@pytest.mark.parametrize("name", ["khronos_CesiumMan", "assimp_Testwuson", "quaternius_Female_Casual"])
def test_remesh_of_rigged_models_is_watertight_and_close(name):
    mesh = trimesh.load(RIGGED / f"{name}.obj", process=False)
    coarse = remeshed(mesh)
    assert coarse.is_watertight
    size = voxel(mesh)
    assert surface_distance(coarse.vertices, mesh).max() < 2 * size
    np.testing.assert_allclose(coarse.bounds, mesh.bounds, atol=2 * size)
    # Inner shells vanish, but nearly all of the input's surface is the outer one.
    assert np.percentile(surface_distance(mesh.sample(2000, seed=0), coarse), 90) < 2 * size
    occupancy, _, pitch = solid_voxels(mesh.vertices, mesh.faces)
    assert occupancy.sum() * pitch**3 == pytest.approx(coarse.volume, rel=0.05)
    if mesh.is_watertight:
        assert coarse.volume == pytest.approx(mesh.volume + mesh.area * LEVEL * size, rel=0.05)


def test_sampling_on_a_sphere():
    sphere = trimesh.creation.icosphere(5)
    points, normals = sample_surface_points(sphere.vertices, sphere.faces, count=5000, seed=3)
    assert points.shape == normals.shape == (5000, 3)
    assert np.abs(np.linalg.norm(points, axis=1) - 1).max() < 1e-3
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.einsum("ij,ij->i", normals, points).min() > 0.99
    again, _ = sample_surface_points(sphere.vertices, sphere.faces, count=5000, seed=3)
    other, _ = sample_surface_points(sphere.vertices, sphere.faces, count=5000, seed=4)
    assert np.array_equal(points, again) and not np.allclose(points, other)


def test_sampling_is_uniform_by_area():
    small = trimesh.creation.box((1, 1, 1))
    large = trimesh.creation.box((2, 2, 2)).apply_translation([5, 0, 0])
    both = trimesh.util.concatenate([small, large])
    points, _ = sample_surface_points(both.vertices, both.faces, count=20000)
    assert (points[:, 0] < 2.5).mean() == pytest.approx(0.2, abs=0.01)


def test_prepared_points_are_in_the_unit_cube_on_the_input():
    mesh = trimesh.creation.torus(1.0, 0.3).apply_scale(7.0).apply_translation([3.0, 40.0, -2.0])
    points, cube = prepare_points(mesh.vertices, mesh.faces, count=4096)
    assert points.shape == (4096, 6)
    assert np.abs(points[:, :3]).max() <= 0.5
    np.testing.assert_allclose(np.linalg.norm(points[:, 3:], axis=1), 1.0)
    assert surface_distance(cube.invert(points[:, :3]), mesh).max() < 2 * voxel(mesh)
    # Normals point outward: a step along them moves away from the tube's core circle.
    def to_core(p):
        p = cube.invert(p) - [3.0, 40.0, -2.0]
        return np.hypot(np.hypot(p[:, 0], p[:, 1]) - 7.0, p[:, 2])
    assert (to_core(points[:, :3] + 0.01 * points[:, 3:]) > to_core(points[:, :3])).all()


def test_truncated_distance_matches_every_voxel_queried():
    torus = trimesh.creation.torus(1.0, 0.3)
    distance, origin, pitch = truncated_distance(torus.vertices, torus.faces, resolution=40)
    centres = origin + pitch * np.indices(distance.shape).reshape(3, -1).T
    exact = np.minimum(surface_distance(centres, torus), BAND * pitch).reshape(distance.shape)
    np.testing.assert_allclose(distance, exact, atol=1e-6)
    assert (distance < BAND * pitch).any() and (distance[0] == np.float32(BAND * pitch)).all()


def test_solid_voxels_of_a_sphere():
    sphere = trimesh.creation.icosphere(4, radius=0.5).apply_translation([2.0, 0.0, 0.0])
    occupancy, origin, pitch = solid_voxels(sphere.vertices, sphere.faces, resolution=64)
    assert pitch == pytest.approx(1.0 / 64, rel=1e-3)
    radius = 0.5 + LEVEL * pitch
    assert occupancy.sum() * pitch**3 == pytest.approx(4 / 3 * np.pi * radius**3, rel=0.03)
    # Voxel centres are origin + pitch * index: occupied ones lie within the offset sphere.
    centres = origin + pitch * np.argwhere(occupancy)
    assert np.linalg.norm(centres - [2.0, 0.0, 0.0], axis=1).max() < radius + 0.5 * pitch


def test_solid_voxels_of_a_torus_keep_the_hole():
    torus = trimesh.creation.torus(1.0, 0.3)
    occupancy, origin, pitch = solid_voxels(torus.vertices, torus.faces, resolution=64)
    def occupied(point):
        return occupancy[tuple(np.round((np.asarray(point) - origin) / pitch).astype(int))]
    assert not occupied([0.0, 0.0, 0.0]) and occupied([1.0, 0.0, 0.0]) and occupied([0.0, -1.0, 0.0])
    radius = 0.3 + LEVEL * pitch
    assert occupancy.sum() * pitch**3 == pytest.approx(2 * np.pi**2 * 1.0 * radius**2, rel=0.03)
