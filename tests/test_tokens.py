"""Skeleton tokens: exact round trips, both orderings as the paper defines them, and repair."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import RIGGED, rigged_models, requires_shared
from rigcli.errors import SkeletonError
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skeleton.postprocess import postprocess
from rigcli.choices import ORDERINGS
from rigcli.skeleton.tokens import BINS, BOS, EOS, decode, dequantize, encode, quantize

HALF_BIN = 0.5 / BINS


def random_tree(rng: np.random.Generator, count: int) -> Skeleton:
    """Joints on distinct bin centres, each joined to a random earlier joint."""
    cells = rng.choice(BINS**3, size=count, replace=False)
    bins = np.stack(np.unravel_index(cells, (BINS,) * 3), axis=1)
    joints = dequantize(bins) + rng.uniform(-0.9 * HALF_BIN, 0.9 * HALF_BIN, size=(count, 3))
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, count)])
    order = rng.permutation(count)  # the root need not be joint 0
    inverse = np.argsort(order)
    return Skeleton(joints[order], np.where(parents[order] >= 0, inverse[parents[order]], -1),
                    [f"j{i}" for i in range(count)])


def edge_set(bones: np.ndarray) -> set[frozenset[int]]:
    return {frozenset(map(int, b)) for b in bones}


def assert_round_trip(skeleton: Skeleton, ordering: str) -> None:
    tokens = encode(skeleton, ordering)
    assert tokens.shape == (6 * len(skeleton.bones),) and tokens.min() >= 0 and tokens.max() < BINS
    joints, bones = decode(np.concatenate([[BOS], tokens, [EOS]]))
    # Match decoded joints to the originals through their bins, then compare positions and topology.
    lookup = {tuple(b): i for i, b in enumerate(quantize(skeleton.joints))}
    original = np.array([lookup[tuple(b)] for b in quantize(joints)])
    assert len(original) == len(skeleton)
    assert np.abs(joints - skeleton.joints[original]).max() <= HALF_BIN + 1e-12
    assert edge_set(original[bones]) == edge_set(skeleton.bones)
    if ordering == "hier":
        assert original[bones[0, 0]] == skeleton.root


@pytest.mark.parametrize("ordering", ORDERINGS)
def test_random_trees_round_trip(ordering: str) -> None:
    rng = np.random.default_rng(0)
    for count in [2, 3, 5, 17, 60, 101]:
        assert_round_trip(random_tree(rng, count), ordering)


@requires_shared
@pytest.mark.parametrize("ordering", ORDERINGS)
def test_artist_skeletons_round_trip(ordering: str) -> None:
    exact = 0
    for name in rigged_models():
        skeleton, _ = read_rignet(RIGGED / f"{name}_rig.txt")
        unit = UnitCube.fit(skeleton.joints).apply_skeleton(skeleton)
        # Joints that share a bin cannot survive quantization as two joints; skip those rigs.
        if len(np.unique(quantize(unit.joints), axis=0)) < len(unit):
            continue
        assert_round_trip(unit, ordering)
        exact += 1
    assert exact >= 20


def test_spatial_order_is_z_then_y_then_x() -> None:
    # A chain whose joints are given out of order; z is the vertical axis.
    joints = np.array([[0.0, 0.0, 0.3], [0.2, 0.0, -0.3], [-0.2, 0.0, -0.3], [0.0, 0.1, 0.0]])
    skeleton = Skeleton(joints, [-1, 3, 3, 0], ["head", "foot_r", "foot_l", "hips"])
    tokens = encode(skeleton, "spatial").reshape(-1, 2, 3)
    sorted_bins = quantize(joints[[2, 1, 3, 0]])  # foot_l, foot_r (x ascending), hips, head
    # Bones by lower sorted index: (foot_l, hips), (foot_r, hips), (hips, head).
    expected = sorted_bins[[[0, 2], [1, 2], [2, 3]]]
    assert (tokens == expected).all()


def test_hierarchical_order_goes_layer_by_layer_grouped_by_parent() -> None:
    #        root(0)
    #       /      \
    #    a(1)      b(2)        sorted by height: leaves below their parents
    #    /  \        \
    #  a1    a2       b1
    joints = np.array([[0, 0, 0.4], [-0.2, 0, 0.2], [0.2, 0, 0.1], [-0.3, 0, -0.3], [-0.1, 0, -0.2], [0.3, 0, -0.4]])
    skeleton = Skeleton(joints, [-1, 0, 0, 1, 1, 2], ["root", "a", "b", "a1", "a2", "b1"])
    tokens = encode(skeleton, "hier").reshape(-1, 2, 3)
    names = {tuple(b): n for n, b in zip(skeleton.names, quantize(joints))}
    written = [(names[tuple(p)], names[tuple(c)]) for p, c in tokens]
    # Sorted indices (by z): b1 0, a1 1, a2 2, b 3, a 4, root 5. Layer 1: root's children by index
    # (b before a); layer 2: groups by parent index (b's group first, then a's), children ascending.
    assert written == [("root", "b"), ("root", "a"), ("b", "b1"), ("a", "a1"), ("a", "a2")]


def test_decode_ignores_markers_and_a_cut_off_bone() -> None:
    skeleton = random_tree(np.random.default_rng(1), 6)
    tokens = encode(skeleton, "hier")
    joints, bones = decode(np.concatenate([[BOS], tokens, tokens[:4], [EOS]]))
    assert len(bones) == len(skeleton.bones) and len(joints) == len(skeleton)


def test_postprocess_always_gives_a_valid_skeleton_from_random_tokens() -> None:
    rng = np.random.default_rng(2)
    made = 0
    for trial in range(300):
        length = int(rng.integers(6, 600)) // 6 * 6
        # Mostly coordinates, some markers sprinkled in, clustered so joints repeat and merge.
        tokens = np.where(rng.random(length) < 0.03, EOS, rng.integers(40, 60, size=length))
        joints, bones = decode(tokens)
        try:
            skeleton = postprocess(joints, bones, root=0 if trial % 2 else None)
        except SkeletonError as error:
            # Only a sequence with nothing to build on may be refused.
            assert len(bones) == 0 or "single joint" in str(error)
            continue
        made += 1
        assert len(skeleton.bones) == len(skeleton) - 1 >= 1
        assert np.isfinite(skeleton.joints).all()
    assert made > 250


def test_postprocess_repairs_loops_duplicates_and_pieces() -> None:
    joints = np.array([[0, 0, 0], [0, 0, 0.2], [0, 0, 0.4], [0.3, 0, 0.4], [0.3, 0, 0.4 + 1e-3]])
    # A loop 0-1-2-0, a duplicate bone, a self-loop, joint 3 alone with its near-twin 4.
    bones = np.array([[0, 1], [1, 2], [2, 0], [1, 0], [2, 2], [3, 4]])
    skeleton = postprocess(joints, bones, root=0)
    assert len(skeleton) == 4  # 3 and 4 merged
    edges = edge_set(skeleton.bones)
    assert frozenset({0, 1}) in edges and frozenset({1, 2}) in edges
    assert frozenset({0, 2}) not in edges  # the loop broke at its longest bone
    assert frozenset({2, 3}) in edges  # the lone joint hooked to its nearest joint
    assert skeleton.root == 0


def test_postprocess_spatial_root_is_nearest_the_centroid() -> None:
    joints = np.array([[0, 0, -0.4], [0, 0, 0.05], [0, 0, 0.4]])
    skeleton = postprocess(joints, np.array([[0, 1], [1, 2]]), centroid=np.zeros(3))
    assert skeleton.root == 1 and sorted(skeleton.children(1)) == [0, 2]
