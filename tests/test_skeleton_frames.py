"""Frames and orderings stay straight end to end: the learned skeleton comes back in the mesh's own
frame and units (the paper's released code once mixed its frames up), numbered as asked."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import RIGGED, requires_shared
from rigcli.eval.skeleton import cd_j2j
from rigcli.io.mesh import load_mesh
from rigcli.models import selector_path
from rigcli.pipeline import Rigger
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import from_paper_frame, to_paper_frame
from rigcli.skeleton.order import ordered


def test_paper_frame_is_z_up_and_invertible() -> None:
    up = np.array([[0.0, 1.0, 0.0, 0.0, 1.0, 0.0]])  # a point and a normal, both up in Y-up
    assert np.allclose(to_paper_frame(up), [[0, 0, 1, 0, 0, 1]])
    points = np.random.default_rng(0).normal(size=(5, 3))
    assert np.allclose(from_paper_frame(to_paper_frame(points)), points)


def y_up_figure() -> Skeleton:
    """Hips above two legs, a spine, and two arms from the chest, numbered in no useful order."""
    joints = np.array([[0, 1.6, 0], [0, 1, 0], [-0.2, 0, 0], [0.2, 0, 0], [0, 1.4, 0], [-0.5, 1.4, 0], [0.5, 1.4, 0.1]])
    parents = np.array([4, -1, 1, 1, 1, 4, 4])  # 0 head, 1 hips, 2-3 feet, 4 chest, 5-6 hands
    return Skeleton(joints, parents, ("head", "hips", "lfoot", "rfoot", "chest", "lhand", "rhand"))


def test_hier_ordering_writes_the_root_first_and_every_parent_before_its_children() -> None:
    figure = ordered(y_up_figure(), "hier")
    assert figure.parents[0] == -1
    assert all(parent < child for child, parent in enumerate(figure.parents) if parent >= 0)
    assert figure.names == tuple(f"joint{i}" for i in range(7))
    # The same joints and bones, renumbered: the hips first, then the feet (lowest) and the chest.
    assert np.allclose(figure.joints[:4], [[0, 1, 0], [-0.2, 0, 0], [0.2, 0, 0], [0, 1.4, 0]])
    pairs = lambda s: sorted(tuple(map(tuple, s.joints[bone])) for bone in s.bones)
    assert pairs(figure) == pairs(y_up_figure())


def test_spatial_ordering_sorts_joints_bottom_up_as_the_papers_tokens() -> None:
    figure = ordered(y_up_figure(), "spatial")
    assert list(figure.joints[:, 1]) == sorted(figure.joints[:, 1])
    assert figure.root == 2 and np.allclose(figure.joints[figure.root], [0, 1, 0])


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not selector_path().is_file(), reason="no joint selector is installed")
def test_the_learned_skeleton_follows_the_mesh_into_any_units_and_place() -> None:
    mesh = load_mesh(RIGGED / "khronos_Fox.obj")
    moved = Mesh.from_arrays(mesh.vertices * 40.0 + [3.0, -2.0, 7.0], mesh.faces)
    rigger = Rigger()
    skeleton, skeleton_moved = rigger.skeleton(mesh), rigger.skeleton(moved)
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    assert ((skeleton.joints > low) & (skeleton.joints < high)).all()
    cube = UnitCube.fit(mesh.vertices)
    back = Skeleton((skeleton_moved.joints - [3.0, -2.0, 7.0]) / 40.0, skeleton_moved.parents, skeleton_moved.names)
    # The same skeleton, up to the point sample (a voxel of the 64-voxel grid is 1.6 in these units).
    assert 100 * cd_j2j(cube.apply_skeleton(back), cube.apply_skeleton(skeleton)) < 1.6
