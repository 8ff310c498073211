"""The root finder: rooting a skeleton where it says, its numpy forward pass, and the shipped weights."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch

from conftest import RIGGED, fit_briefly, requires_shared
from rigcli.eval.skeleton import animator_root, root_distance
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import root_path, selector_path, with_surface
from rigcli.pipeline import Rigger
from rigcli.preprocess.prepared import Prepared
from rigcli.rig import Skeleton
from rigcli.skeleton.examples import TURNS, RigExample, rig_example
from rigcli.skeleton.frames import to_paper_frame
from rigcli.skeleton.geometric import RESOLUTION, geometric_skeleton
from rigcli.skeleton.root import (RootConfig, RootFinder, RootSurface, RootSurfaceConfig, curve_axes, joint_structure,
                                  load_root_finder, rooted)
from rigcli.skeleton.select import Selector, SelectorConfig, load_selector
from rigcli.skeleton.selector_net import JointSelector
from rigcli.skeleton.train_root import (RootHead, RootSurfaceHead, curve_bones, load_root_head, make_batch,
                                        make_surface_batch, padded_balls, root_loss, surface_loss, with_structure)

# joint_structure's columns: whether two legs hang from a joint, whether it is the lowest such, its way to the highest joint.
HIPS, LOWEST_HIPS, TO_TOP = 10, 11, 0


def spine() -> Skeleton:
    """A chest rooting a spine down to the pelvis, a leg below it, and an arm to the side."""
    joints = np.array([[0, 1.0, 0], [0, 0.5, 0], [0, 0, 0], [0.5, 1.0, 0]])
    return Skeleton(joints, np.array([-1, 0, 1, 0]), ("chest", "pelvis", "foot", "hand"))


def test_a_joint_near_the_root_becomes_the_root_and_the_bones_turn_away_from_it() -> None:
    skeleton = rooted(spine(), [0.01, 0.5, 0], snap=0.05)
    assert skeleton.names == spine().names and np.array_equal(skeleton.joints, spine().joints)
    assert list(skeleton.parents) == [1, -1, 1, 0]  # the pelvis roots; the chest hangs from it


def test_a_root_beside_a_bone_splits_it() -> None:
    skeleton = rooted(spine(), [0.02, 0.25, 0], snap=0.05)
    assert len(skeleton) == 5 and skeleton.root == 4
    assert np.allclose(skeleton.joints[4], [0.02, 0.25, 0])
    assert sorted(skeleton.children(4)) == [1, 2]  # between the pelvis and the foot, which no longer touch
    assert skeleton.parents[2] == 4 and skeleton.parents[0] == 1


def test_a_root_beyond_the_skeleton_hangs_from_the_nearest_end() -> None:
    skeleton = rooted(spine(), [0, -0.3, 0], snap=0.05)
    assert skeleton.root == 4 and list(skeleton.children(4)) == [2]  # below the foot
    assert len(skeleton.bones) == 4


def biped() -> Skeleton:
    """Z up: a head above a chest, arms from the chest, a spine down to the pelvis, two legs to the ground."""
    joints = np.array([[0, 0, 1.8], [0, 0, 1.4], [0.5, 0, 1.4], [-0.5, 0, 1.4], [0, 0, 1.0],
                       [0.2, 0, 0.5], [0.2, 0, 0.0], [-0.2, 0, 0.5], [-0.2, 0, 0.0]])
    names = tuple("head chest hand.L hand.R pelvis knee.L foot.L knee.R foot.R".split())
    return Skeleton(joints, np.array([-1, 0, 1, 1, 1, 4, 5, 4, 7]), names)


def test_the_legs_hang_from_a_bipeds_pelvis_alone() -> None:
    structure = joint_structure(biped().joints, biped().bones)
    assert np.flatnonzero(structure[:, HIPS]).tolist() == [4] and np.flatnonzero(structure[:, LOWEST_HIPS]).tolist() == [4]
    assert structure[:, TO_TOP].argmax() in (6, 8)  # the feet are farthest from the head
    assert np.allclose(joint_structure(biped().joints @ np.diag([2.0, -1, 1]), biped().bones)[:, HIPS], structure[:, HIPS])


def test_rig_runs_the_root_head_in_numpy_as_torch_runs_it() -> None:
    config = RootConfig(width=32, hidden=16)
    torch.manual_seed(0)
    head = RootHead(config).eval()
    curve = biped()
    hidden = np.random.default_rng(0).normal(size=(len(curve), 32)).astype(np.float32)
    inputs = np.concatenate([hidden, joint_structure(curve.joints, curve.bones)], axis=1)
    mask = torch.ones(1, len(curve), dtype=torch.bool)
    with torch.no_grad():
        theirs = head(torch.as_tensor(inputs)[None], torch.as_tensor(curve.joints, dtype=torch.float32)[None], mask)[0]
    weights = {name: tensor.numpy() for name, tensor in head.state_dict().items()}
    np.testing.assert_allclose(RootFinder(config, weights).position(hidden, curve), theirs.numpy(), atol=1e-5)


@pytest.mark.slow
def test_a_tiny_root_head_learns_to_put_the_root_below_the_joint_its_states_mark() -> None:
    joints = np.random.default_rng(0).normal(size=(TURNS, 6, 3)).astype(np.float32)
    hidden = np.zeros((TURNS, 6, 16), np.float32)
    hidden[:, 2, 0] = 1.0  # the pelvis, say
    artist = joints[:, [2]] - [0, 0, 0.1]  # one joint, the root
    example = RigExample(hidden, joints, artist, np.array([-1]), ("pelvis",), 0, 1.0, "marked")
    example = with_structure(example, np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]))
    torch.manual_seed(0)
    head = RootHead(RootConfig(width=16, hidden=16))
    assert fit_briefly(head, root_loss, make_batch([example]), 300, 1e-2) < 0.02


def curve_and_root(name: str) -> tuple[Skeleton, np.ndarray, float]:
    """The curve skeleton of a `data/rigged` model (z up, as the root finder reads it), its animator's root there, and its diagonal."""
    mesh = load_mesh(RIGGED / f"{name}.obj")
    truth, weights = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    prepared = Prepared(mesh)
    curve = geometric_skeleton(prepared.mesh.vertices, prepared.mesh.faces, solid=prepared.solid(RESOLUTION))
    root = truth.joints[animator_root(truth, weights, mesh.vertices)]
    diagonal = np.linalg.norm(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0))
    return Skeleton(to_paper_frame(curve.joints), curve.parents, curve.names), to_paper_frame(root), diagonal


@requires_shared
def test_a_bipeds_legs_hang_from_its_pelvis_and_a_cows_hips_lie_far_from_its_head() -> None:
    curve, root, diagonal = curve_and_root("khronos_CesiumMan")
    structure = joint_structure(curve.joints, curve.bones)
    assert np.linalg.norm(curve.joints[structure[:, LOWEST_HIPS] == 1] - root) < 0.05 * diagonal
    curve, root, diagonal = curve_and_root("quaternius_Cow")
    structure = joint_structure(curve.joints, curve.bones)
    hips = np.flatnonzero(structure[:, HIPS])
    assert len(hips) == 2  # the front legs' and the hind legs'
    rear = hips[structure[hips, TO_TOP].argmax()]
    assert np.linalg.norm(curve.joints[rear] - root) < 0.05 * diagonal


@pytest.mark.skipif(not root_path().is_file(), reason="no root finder is installed")
def test_a_root_finder_trained_on_another_selector_is_not_used(tmp_path, caplog) -> None:
    config = SelectorConfig(width=32, heads=2, layers=1)
    torch.save({"model": JointSelector(config).state_dict(), "model_config": {"kind": "selector", **config.to_dict()},
                "step": 0}, tmp_path / "other.pt")
    with caplog.at_level(logging.WARNING, logger="rigcli"):
        assert Rigger(selector_checkpoint=tmp_path / "other.pt").root_finder is None
    assert "trained on another joint selector" in caplog.text


def test_a_new_last_layer_keeps_the_selectors_digest_and_a_new_trunk_does_not() -> None:
    config = SelectorConfig(width=16, heads=2, layers=1)
    weights = {name: value.numpy() for name, value in JointSelector(config).state_dict().items()}
    digest = Selector(config, weights).digest()
    assert Selector(config, dict(weights, **{"head.1.bias": weights["head.1.bias"] + 1})).digest() == digest
    assert Selector(config, dict(weights, **{"head.0.bias": weights["head.0.bias"] + 1})).digest() != digest


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not root_path().is_file(), reason="no root finder is installed")
@pytest.mark.parametrize("name", ["khronos_CesiumMan", "quaternius_Dolphin"])
def test_the_shipped_root_finder_roots_a_biped_at_the_pelvis_and_a_dolphin_in_its_body(name) -> None:
    # The curve skeleton's own roots are 17% and 8% of the diagonal away from the artists'.
    mesh = load_mesh(RIGGED / f"{name}.obj")
    truth, weights = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    rigger = Rigger(ordering="hier")
    assert rigger.root_finder is not None and rigger.root_finder.surface is not None
    skeleton = rigger.skeleton(mesh)
    assert skeleton.root == 0  # hier: the root first
    assert root_distance(skeleton, truth, animator_root(truth, weights, mesh.vertices), mesh.vertices) < 0.05


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not selector_path().is_file(), reason="no joint selector is installed")
def test_training_reads_each_examples_own_curve_and_remakes_a_stale_cached_one(tmp_path) -> None:
    example = rig_example(load_selector(selector_path()), RIGGED, "khronos_RiggedSimple")
    torch.save({example.name: np.array([[0, 1]])}, tmp_path / "bones.pt")  # of another curve
    bones = curve_bones(RIGGED, [example], tmp_path / "bones.pt")[example.name]
    curve, _, _ = curve_and_root("khronos_RiggedSimple")
    assert np.array_equal(bones, curve.bones) and len(bones) == example.joints.shape[1] - 1
    assert np.array_equal(torch.load(tmp_path / "bones.pt", weights_only=False)[example.name], bones)
    structured = with_structure(example, bones)
    assert structured.hidden.shape == (TURNS, len(curve), example.hidden.shape[-1] + joint_structure(curve.joints, bones).shape[1])


def test_the_curve_axes_run_along_its_length_across_it_and_up() -> None:
    joints = np.array([[0, 0, 0.5], [1.0, 0.1, 0.5], [2.0, -0.1, 0.5], [1.0, 0.3, 0.0]])
    axes = curve_axes(joints)
    assert abs(axes[0, 0]) > 0.99 and np.allclose(axes[2], [0, 0, 1]) and np.allclose(axes @ axes.T, np.eye(3), atol=1e-9)


def test_rig_runs_the_surface_stage_in_numpy_as_torch_runs_it() -> None:
    config = RootSurfaceConfig(width=16, count=32)
    torch.manual_seed(0)
    head = RootSurfaceHead(config).eval()
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.uniform(-0.5, 0.5, (500, 3)), rng.normal(size=(500, 3))], axis=1).astype(np.float32)
    start, axes = np.array([0.05, 0.0, -0.1]), curve_axes(biped().joints)
    points, mask = padded_balls(cloud, start, axes, [config.near, config.far], config.count, np.random.default_rng(1))
    with torch.no_grad():
        theirs = head(torch.as_tensor(points)[None], torch.as_tensor(mask)[None])[0].numpy()
    stage = RootSurface(config, {name: tensor.numpy() for name, tensor in head.state_dict().items()})
    ours = stage.step([points[i][mask[i]] for i in range(len(points))])
    np.testing.assert_allclose(ours, theirs, atol=1e-5)
    assert np.abs(ours).max() <= config.reach
    moved = stage.moved(start, cloud, biped().joints)
    assert moved.shape == (3,) and np.abs(moved - start).max() <= config.reach


def test_a_root_finder_with_a_surface_stage_reads_back_with_it(tmp_path) -> None:
    torch.manual_seed(0)
    root, surface = RootHead(RootConfig(width=8, hidden=8)), RootSurfaceHead(RootSurfaceConfig(width=8))
    model, config = with_surface(root.state_dict(), {"kind": "root", **root.config.to_dict()},
                                 (surface.state_dict(), surface.config.to_dict()))
    torch.save({"model": model, "model_config": config, "step": 0}, tmp_path / "root.pt")
    finder = load_root_finder(tmp_path / "root.pt")
    assert finder.surface is not None and finder.surface.config == RootSurfaceConfig(width=8)
    assert set(finder.weights) == set(root.state_dict()) and set(finder.surface.weights) == set(surface.state_dict())
    assert set(load_root_head(tmp_path / "root.pt").state_dict()) == set(root.state_dict())  # to train a new stage from


@pytest.mark.slow
def test_a_tiny_surface_stage_learns_to_move_the_root_to_the_middle_of_a_ball() -> None:
    rng = np.random.default_rng(0)
    normals = rng.normal(size=(2000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    cloud = np.concatenate([0.15 * normals, normals], axis=1).astype(np.float32)  # a ball about the root
    joints = np.tile(np.array([[-0.3, 0, 0], [0, 0, 0], [0.3, 0, 0.01]], np.float32), (TURNS, 1, 1))
    example = RigExample(np.zeros((TURNS, 3, 4), np.float32), joints, np.zeros((TURNS, 1, 3), np.float32),
                         np.array([-1]), ("root",), 0, 1.0, "ball")
    starts = {"ball": np.tile([0.06, -0.04, 0.05], (TURNS, 1))}
    head = RootSurfaceHead(RootSurfaceConfig(width=16, count=64))
    torch.manual_seed(0)
    before = surface_loss(head, make_surface_batch([example], {"ball": cloud}, starts, head.config)(torch.Generator().manual_seed(9), 32))
    fit_briefly(head, surface_loss, make_surface_batch([example], {"ball": cloud}, starts, head.config), 300, 1e-2)
    after = surface_loss(head, make_surface_batch([example], {"ball": cloud}, starts, head.config)(torch.Generator().manual_seed(9), 32))
    assert after < 0.5 * before
