"""Part features: connected parts through welded vertices, each vertex's part's share of the area."""

from __future__ import annotations

import numpy as np
import trimesh

from rigcli.skinning.parts import MANY_PARTS, part_features


def test_one_part_even_when_its_vertices_are_split_at_every_face() -> None:
    box = trimesh.creation.box(extents=(1, 2, 3))
    box.unmerge_vertices()  # as UV seams leave a mesh: 36 vertices, no two faces sharing one
    features = part_features(box.vertices, box.faces)
    assert features.shape == (36, 2)
    np.testing.assert_allclose(features, [[1.0, 0.0]] * 36)


def test_separate_parts_get_their_area_share_and_the_count_on_a_log_scale() -> None:
    big = trimesh.creation.box(extents=(2, 2, 2))  # area 24
    small = trimesh.creation.box(extents=(1, 1, 1))  # area 6, set apart
    small.apply_translation((5, 0, 0))
    mesh = trimesh.util.concatenate([big, small])
    features = part_features(mesh.vertices, mesh.faces)
    np.testing.assert_allclose(features[: len(big.vertices), 0], 0.8, rtol=1e-5)
    np.testing.assert_allclose(features[len(big.vertices):, 0], 0.2, rtol=1e-5)
    np.testing.assert_allclose(features[:, 1], np.log(2) / np.log(MANY_PARTS), rtol=1e-5)
