import colorsys

import numpy as np
import PIL.Image
import pytest
import scipy.sparse
import trimesh

from rigcli.errors import RigcliError
from rigcli.export import preview
from rigcli.export.preview import BACKGROUND, BONE, JOINT, MARGIN, joint_colours, preview_image, render_preview
from rigcli.rig import Mesh, Rig, Skeleton

SIZE = 128


EXTENTS = np.array([2.0, 1.0, 0.5])


def box_rig(weighted_to: int | None = None) -> Rig:
    """A box wider than tall centred at the origin: the root at the centre, a joint towards either end."""
    box = trimesh.creation.box(extents=EXTENTS)
    joints = np.array([[0.0, 0.0, 0.0], [0.6, 0.25, 0.15], [-0.6, 0.0, 0.0]])
    skeleton = Skeleton(joints, np.array([-1, 0, 0]), ["root", "right", "left"])
    nearest = np.linalg.norm(box.vertices[:, None] - joints[None], axis=2).argmin(axis=1)
    weights = np.eye(3)[nearest if weighted_to is None else np.full(len(box.vertices), weighted_to)]
    return Rig(Mesh.from_arrays(box.vertices, box.faces), skeleton, weights)


def panel_pixels(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the front and the side panel put world points (x, y) for a model in `EXTENTS` about the origin."""
    scale = SIZE * (1 - 2 * MARGIN) / EXTENTS.max()
    front = np.stack([SIZE / 2 + points[:, 0] * scale, SIZE / 2 - points[:, 1] * scale], axis=1)
    side = np.stack([SIZE + SIZE / 2 - points[:, 2] * scale, SIZE / 2 - points[:, 1] * scale], axis=1)
    return front, side


def covered(pixels: np.ndarray) -> np.ndarray:
    return (pixels != BACKGROUND).any(axis=2)


def test_image_is_two_square_panels_with_the_model_inside_its_projected_box():
    image = preview_image(box_rig(), SIZE)
    assert image.size == (2 * SIZE, SIZE) and image.mode == "RGB"
    front = covered(np.asarray(image)[:, :SIZE])
    (left, top), (right, bottom) = panel_pixels(np.array([[-1.0, 0.5, 0], [1.0, -0.5, 0]]))[0]
    rows, columns = np.nonzero(front)
    assert abs(columns.min() - left) <= 1 and abs(columns.max() - right) <= 1
    assert abs(rows.min() - top) <= 1 and abs(rows.max() - bottom) <= 1
    assert front[int(top) + 1 : int(bottom), int(left) + 1 : int(right)].all()  # a box seen face-on is solid


def test_front_view_keeps_the_shape_and_side_view_shows_depth():
    image = np.asarray(preview_image(box_rig(), SIZE))
    for panel, wider in ((image[:, :SIZE], True), (image[:, SIZE:], False)):
        rows, columns = np.nonzero(covered(panel))
        width, height = np.ptp(columns), np.ptp(rows)
        assert (width > 1.5 * height) if wider else (height > 1.5 * width)


def test_joint_dots_are_drawn_at_the_projected_joints_over_the_mesh():
    rig = box_rig()
    image = np.asarray(preview_image(rig, SIZE))
    front, side = panel_pixels(rig.skeleton.joints)
    for joint, (x, y) in enumerate(front):
        assert tuple(image[round(y), round(x)]) == (BONE if joint == rig.skeleton.root else JOINT)
    # from the side the left joint hides behind the root, which stays on top
    assert tuple(image[round(side[1, 1]), round(side[1, 0])]) == JOINT
    assert tuple(image[round(side[0, 1]), round(side[0, 0])]) == BONE


def test_a_mesh_weighted_to_one_joint_is_that_joints_colour_shaded():
    image = np.asarray(preview_image(box_rig(weighted_to=2), SIZE)).astype(float) / 255
    hue, saturation, value = colorsys.rgb_to_hsv(*joint_colours(3)[2])
    # the upper half of the front face, away from the skeleton drawn along the middle
    patch = image[SIZE // 2 - 27 : SIZE // 2 - 20, 20:110].reshape(-1, 3)
    for pixel in patch:
        h, s, v = colorsys.rgb_to_hsv(*pixel)
        assert abs(h - hue) < 0.01 and abs(s - saturation) < 0.02 and 0.3 * value < v <= value


def test_nearer_surfaces_hide_farther_ones(monkeypatch):
    near = trimesh.creation.box(extents=(1.0, 1.0, 0.2)).apply_translation((0.0, 0.0, 1.0))
    far = trimesh.creation.box(extents=(2.0, 2.0, 0.2)).apply_translation((0.0, 0.0, -1.0))
    mesh = Mesh.from_parts([near, far])
    skeleton = Skeleton(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), np.array([-1, 0]), ["near", "far"])
    weights = np.eye(2)[np.repeat([0, 1], [len(near.vertices), len(far.vertices)])]
    rig = Rig(mesh, skeleton, weights)
    image = np.asarray(preview_image(rig, SIZE)).astype(float) / 255
    scale = SIZE * (1 - 2 * MARGIN) / 2.2  # the far box spans 2 units, both of them 2.2 deep
    hues = [colorsys.rgb_to_hsv(*colour)[0] for colour in joint_colours(2)]
    for offset, joint in ((0.3, 0), (0.8, 1)):  # over the near box, then beside it
        pixel = image[round(SIZE / 2 - offset * scale), round(SIZE / 2 + offset * scale)]
        assert abs(colorsys.rgb_to_hsv(*pixel)[0] - hues[joint]) < 0.01
    monkeypatch.setattr(preview, "FRAGMENTS_PER_CHUNK", 500)  # the z-buffer carries over between chunks
    assert (np.asarray(preview_image(rig, SIZE)).astype(float) / 255 == image).all()


def test_sparse_weights_render_like_dense_ones():
    rig = box_rig()
    sparse = Rig(rig.mesh, rig.skeleton, scipy.sparse.csr_matrix(rig.weights))
    assert preview_image(sparse, SIZE).tobytes() == preview_image(rig, SIZE).tobytes()


def test_rendering_is_deterministic():
    rig = box_rig()
    assert preview_image(rig, SIZE).tobytes() == preview_image(rig, SIZE).tobytes()


def test_a_single_joint_outside_the_mesh_is_framed_and_drawn():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    skeleton = Skeleton(np.array([[0.0, 2.0, 0.0]]), np.array([-1]), ["root"])
    rig = Rig(Mesh.from_arrays(box.vertices, box.faces), skeleton, np.ones((len(box.vertices), 1)))
    image = np.asarray(preview_image(rig, SIZE))
    top = round(SIZE * MARGIN)  # the joint is the top of the bounding box, in both panels
    assert tuple(image[top, SIZE // 2]) == BONE and tuple(image[top, SIZE + SIZE // 2]) == BONE


def test_huge_meshes_are_simplified_without_changing_the_picture(monkeypatch):
    sphere = trimesh.creation.icosphere(subdivisions=6)
    skeleton = Skeleton(np.zeros((1, 3)), np.array([-1]), ["root"])
    rig = Rig(Mesh.from_arrays(sphere.vertices, sphere.faces), skeleton, np.ones((len(sphere.vertices), 1)))
    full = covered(np.asarray(preview_image(rig, 64)))
    monkeypatch.setattr(preview, "MAX_FACES", 1000)
    simplified = covered(np.asarray(preview_image(rig, 64)))
    assert (full != simplified).mean() < 0.01  # the silhouette moves by a pixel at most, no holes
    vertices, faces, _ = preview.clustered(sphere.vertices, sphere.faces, np.zeros_like(sphere.vertices), 0.1)
    assert len(faces) < len(sphere.faces) / 10 and faces.max() < len(vertices)


def test_render_preview_writes_the_image(tmp_path):
    render_preview(box_rig(), tmp_path / "rig.png", SIZE)
    with PIL.Image.open(tmp_path / "rig.png") as written:
        assert written.format == "PNG" and written.size == (2 * SIZE, SIZE)


def test_a_failed_write_leaves_no_file(tmp_path, monkeypatch):
    def fail(image, path, **options):
        open(path, "wb").write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(PIL.Image.Image, "save", fail)
    with pytest.raises(RigcliError, match="disk full"):
        render_preview(box_rig(), tmp_path / "rig.png", SIZE)
    with pytest.raises(RigcliError, match="extension"):
        render_preview(box_rig(), tmp_path / "rig.unknown", SIZE)
    assert list(tmp_path.iterdir()) == []
