import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from rigcli.data.synth import objects
from rigcli.data.synth.body import Box, Disc
from rigcli.data.synth.draft import SkeletonBuilder, finish

GENERATORS = {"plant": objects.sample_plant, "mechanism": objects.sample_mechanism}
BONES = {"plant": (5, 80), "mechanism": (2, 100)}
KINDS = {
    "plant": {"tree", "flower", "cactus", "tuft"},
    "mechanism": {"lamp", "robot_arm", "chain", "chest", "laptop", "cabinet", "scissors", "pliers",
                  "car", "cart", "flail", "nunchaku", "robot"},
}
GROUPS = {"object", "robot", "accessory", "toy", "vehicle", "weapon"}
SEEDS = range(20)


def inside(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Which `points` the closed mesh encloses (trimesh's `contains` needs rtree, not installed)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.float32(vertices)), o3d.core.Tensor(np.uint32(faces)))
    return scene.compute_occupancy(o3d.core.Tensor(np.float32(points))).numpy() > 0.5


def test_box_signed_distance_is_exact_inside_outside_and_at_rounded_corners():
    rotation = Rotation.from_euler("y", 30, degrees=True).as_matrix()
    half = np.array([0.5, 0.2, 0.1])
    box = Box(0, np.array([1.0, 2.0, 3.0]), half, rotation, rounding=0.05)
    local = np.array([[0.0, 0.0, 0.0], [0.8, 0.0, 0.0], [0.0, 0.0, -0.1], [0.55, 0.25, 0.0]])
    points = box.center + local @ rotation.T
    corner = np.linalg.norm([0.05 + 0.05, 0.05 + 0.05, 0.0]) - 0.05
    np.testing.assert_allclose(box.distance(points), [-0.1, 0.3, 0.0, corner], atol=1e-12)
    low, high = box.bounds()
    np.testing.assert_allclose(high - low, 2 * np.abs(rotation) @ half)


def test_disc_signed_distance_along_its_normal_and_radius():
    normal = np.array([0.0, 0.6, 0.8])
    disc = Disc(0, np.zeros(3), normal, radius=0.5, half_thickness=0.05, rounding=0.02)
    in_plane = np.array([1.0, 0.0, 0.0])
    points = np.stack([np.zeros(3), 0.3 * normal, 0.9 * in_plane, -0.05 * normal])
    np.testing.assert_allclose(disc.distance(points), [-0.05, 0.25, 0.4, 0.0], atol=1e-12)
    # The bounds hold every point of the solid: sample densely and keep those inside.
    samples = np.random.default_rng(0).uniform(-0.6, 0.6, (20000, 3))
    solid = samples[disc.distance(samples) <= 0]
    low, high = disc.bounds()
    assert len(solid) > 100 and (solid >= low - 1e-9).all() and (solid <= high + 1e-9).all()


def test_curve_steps_evenly_and_lift_turns_it_upward():
    rng = np.random.default_rng(0)
    flat = objects.curve(np.zeros(3), objects.ACROSS, 2.0, 10, bend=0.0, lift=0.0, rng=rng)
    np.testing.assert_allclose(flat[-1], [2.0, 0.0, 0.0], atol=1e-12)
    rising = objects.curve(np.zeros(3), objects.ACROSS, 2.0, 10, bend=0.1, lift=0.3, rng=rng)
    steps = np.linalg.norm(np.diff(np.vstack([np.zeros(3), rising]), axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.2)
    assert (np.diff(rising[:, 1]) > 0).all()


def test_hinge_joint_sits_inside_its_part():
    builder, shapes = SkeletonBuilder(), []
    root = builder.add("base", None, np.zeros(3), 0.1)
    pivot, end = np.array([0.0, 1.0, 0.0]), np.array([0.0, 1.0, 1.0])
    lid = objects.hinge(builder, shapes, "lid", root, pivot, end, objects.ACROSS, 0.8, 0.1)
    assert {shape.joint for shape in shapes} == {lid}
    distance = np.min([shape.distance(np.stack([pivot, end])) for shape in shapes], axis=0)
    assert (distance < 0).all()


@pytest.mark.parametrize("family", GENERATORS)
def test_drafts_are_valid_and_every_kind_appears(family):
    kinds = set()
    low, high = BONES[family]
    for seed in range(300):
        draft = GENERATORS[family](np.random.default_rng(seed))
        skeleton = draft.skeleton
        assert low <= len(skeleton.bones) <= high
        assert {shape.joint for shape in draft.shapes} <= set(range(len(skeleton)))
        bones = skeleton.joints[skeleton.bones]
        assert (np.linalg.norm(bones[:, 0] - bones[:, 1], axis=1) > 0).all()
        assert draft.category == family
        kinds.add(draft.tags[-1])
        if family == "mechanism":
            assert draft.tags[0] in GROUPS
    assert kinds == KINDS[family]


@pytest.fixture(scope="module", params=list(GENERATORS))
def finished(request):
    samples = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        samples.append(finish(GENERATORS[request.param](rng), rng, seed))
    return samples


@pytest.mark.slow
def test_finished_samples_are_closed_weighted_and_hold_their_joints(finished):
    for sample in finished:
        mesh, skeleton = sample.rig.mesh.to_trimesh(), sample.rig.skeleton
        assert mesh.is_watertight, sample.tags
        # One body: at most a sliver of a cavity between overlapping blobs.
        largest = max(len(part.vertices) for part in mesh.split(only_watertight=False))
        assert largest >= 0.99 * len(mesh.vertices), sample.tags
        weights = sample.rig.dense_weights()
        np.testing.assert_allclose(weights.sum(axis=1), 1.0)
        assert (weights.max(axis=1) > 0).all()
        inner = [j for j in range(len(skeleton)) if len(skeleton.children(j))]
        held = inside(mesh.vertices, mesh.faces, skeleton.joints[inner])
        assert held.mean() >= 0.85, (sample.tags, [skeleton.names[j] for j in np.array(inner)[~held]])


@pytest.mark.parametrize("family", GENERATORS)
def test_generators_are_deterministic_per_seed(family):
    first, again, other = (GENERATORS[family](np.random.default_rng(seed)) for seed in (7, 7, 8))
    assert first.skeleton.names == again.skeleton.names
    np.testing.assert_array_equal(first.skeleton.joints, again.skeleton.joints)
    assert len(first.shapes) == len(again.shapes)
    assert not (first.skeleton.names == other.skeleton.names
                and np.array_equal(first.skeleton.joints, other.skeleton.joints))
