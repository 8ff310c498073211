"""Headless previews of a rig: the mesh coloured by its skinning weights, the skeleton drawn over it.

Two orthographic panels side by side, front (looking along -Z, Y up) and side (from +X), rasterized
with numpy into a z-buffer, so a preview needs no display, no OpenGL and no plotting library.
"""

from __future__ import annotations

import colorsys
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import scipy.sparse
from PIL import Image, ImageDraw

from rigcli.errors import RigcliError
from rigcli.io.atomic import atomic_output
from rigcli.rig import Rig

# Camera frames as rows (right, up, towards the viewer): world points map to (x, y, depth).
FRONT = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
SIDE = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
VIEWS = (FRONT, SIDE)

BACKGROUND = (246, 246, 244)
UNWEIGHTED = np.array([0.6, 0.6, 0.6])  # the colour of whatever share of a vertex no joint claims
BONE = (25, 25, 30)
HALO = (255, 255, 255)
JOINT = (255, 255, 255)

# Light from the upper left, in camera coordinates; both sides of a face are lit the same, because
# artists' meshes do not always wind their faces consistently.
LIGHT = np.array([-0.4, 0.6, 1.0]) / np.linalg.norm([-0.4, 0.6, 1.0])
AMBIENT = 0.35

MARGIN = 0.06  # of a panel, left empty around the model
MAX_FACES = 200_000  # above this, faces finer than a pixel are merged (see `clustered`)
FRAGMENTS_PER_CHUNK = 4_000_000  # bounds memory when many large triangles cover the panel
GOLDEN = 0.6180339887498949


def joint_colours(count: int) -> np.ndarray:
    """`(count,3)` RGB in [0,1]: hues a golden-ratio step apart, so neighbouring joints never look alike."""
    hues = [(i * GOLDEN) % 1.0 for i in range(count)]
    return np.array([colorsys.hsv_to_rgb(hue, 0.65, 0.95) for hue in hues]).reshape(-1, 3)


def preview_image(rig: Rig, size: int = 512) -> Image.Image:
    """An RGB image `(2*size, size)`: the front and side panels of `rig`, each `size` pixels square."""
    vertices, faces = rig.mesh.vertices, np.asarray(rig.mesh.faces, np.int64).reshape(-1, 3)
    colours = vertex_colours(rig.weights, len(rig.skeleton))
    joints = rig.skeleton.joints
    # One bounding box and one scale for both panels, so they line up and compare.
    points = np.concatenate([vertices, joints])
    low, high = points.min(axis=0), points.max(axis=0)
    centre = (low + high) / 2
    scale = size * (1 - 2 * MARGIN) / max(float(np.max(high - low)), 1e-12)
    if len(faces) > MAX_FACES:
        vertices, faces, colours = clustered(vertices, faces, colours, 1 / scale)
    normals = face_normals(vertices, faces)

    image = Image.new("RGB", (2 * size, size), BACKGROUND)
    draw = ImageDraw.Draw(image)
    for panel, view in enumerate(VIEWS):
        project = screen_transform(view, centre, scale, size)
        pixels = shade(project(vertices), faces, colours, normals @ view.T, size)
        image.paste(Image.fromarray(pixels), (panel * size, 0))
        draw_skeleton(draw, project(joints)[:, :2] + (panel * size, 0), rig.skeleton.parents, size)
    return image


def render_preview(rig: Rig, path: str | os.PathLike, size: int = 512) -> None:
    """Write `preview_image(rig, size)` atomically, in the format the extension names (.png, .jpg)."""
    write_image(preview_image(rig, size), path)


def write_image(image: Image.Image, path: str | os.PathLike) -> None:
    """Save `image` atomically; the format comes from the extension, since the temporary name has none."""
    kind = image_format(path)
    with atomic_output(path) as temporary:
        image.save(temporary, format=kind, **({"quality": 88} if kind == "JPEG" else {}))


def image_format(path: str | os.PathLike) -> str:
    """The image format `path`'s extension names (PNG, JPEG, ...); `RigcliError` if it names none."""
    suffix = Path(path).suffix.lower()
    kind = Image.registered_extensions().get(suffix)
    if kind is None:
        raise RigcliError(f"output {path}: unknown image extension {suffix or '(none)'!r}; use .png or .jpg")
    return kind


def vertex_colours(weights: np.ndarray | scipy.sparse.spmatrix, joint_count: int) -> np.ndarray:
    """`(V,3)` the weights' blend of joint colours, dense or sparse weights alike."""
    weights_sum = np.asarray(weights.sum(axis=1)).reshape(-1, 1)
    blended = np.asarray(weights @ joint_colours(joint_count))
    return (blended + (1 - weights_sum).clip(min=0) * UNWEIGHTED).clip(0, 1)


def clustered(
    vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray, pitch: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mesh simplified by vertex clustering: vertices merged per grid cell of side `pitch`.

    Each cell's vertices become one at their mean position and colour; faces left with fewer than
    three corners vanish, and faces left with the same three corners are kept once. With `pitch` a
    pixel, the image barely changes, but the face count is bounded by the pixels the surface covers.
    """
    cells = np.floor((vertices - vertices.min(axis=0)) / pitch).astype(np.int64)
    side = cells.max() + 1
    key = (cells[:, 0] * side + cells[:, 1]) * side + cells[:, 2]
    _, cluster, counts = np.unique(key, return_inverse=True, return_counts=True)
    means = np.zeros((len(counts), 6))
    np.add.at(means, cluster, np.concatenate([vertices, colours], axis=1))
    means /= counts[:, None]
    corners = np.sort(cluster[faces], axis=1)
    corners = corners[(corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2])]
    return means[:, :3], np.unique(corners, axis=0), means[:, 3:]


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """`(F,3)` unit normals (zero for degenerate faces)."""
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    return normals / np.linalg.norm(normals, axis=1, keepdims=True).clip(min=1e-30)


def screen_transform(
    view: np.ndarray, centre: np.ndarray, scale: float, size: int
) -> Callable[[np.ndarray], np.ndarray]:
    """Maps world points `(N,3)` to panel pixels (x right, y down) and depth (larger is nearer)."""

    def project(points: np.ndarray) -> np.ndarray:
        camera = (points - centre) @ view.T * scale
        return np.stack([size / 2 + camera[:, 0], size / 2 - camera[:, 1], camera[:, 2]], axis=1)

    return project


def shade(
    screen: np.ndarray, faces: np.ndarray, colours: np.ndarray, normals: np.ndarray, size: int
) -> np.ndarray:
    """`(size,size,3)` uint8: the nearest face at each pixel centre, flat Lambert-shaded.

    Flat shading shows the mesh as it is: a low-poly box stays a box, a dense mesh looks smooth anyway.
    """
    face, barycentric = rasterize(screen, faces, size)
    pixels = np.empty((size * size, 3))
    pixels[:] = np.array(BACKGROUND) / 255
    hit = np.flatnonzero(face >= 0)
    corners = faces[face[hit]]
    weights = barycentric[hit, :, None]
    colour = (colours[corners] * weights).sum(axis=1)
    light = AMBIENT + (1 - AMBIENT) * np.abs(normals[face[hit]] @ LIGHT)
    pixels[hit] = colour * light[:, None]
    return np.round(pixels * 255).astype(np.uint8).reshape(size, size, 3)


def rasterize(screen: np.ndarray, faces: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the nearest face `(size*size,)` (-1 where none) and its barycentric weights `(size*size,3)`.

    Every triangle is tested at the pixel centres in its bounding box, all triangles at once, in chunks
    of about `FRAGMENTS_PER_CHUNK` tests; each chunk's nearest fragments then update the z-buffer.
    """
    depth = np.full(size * size, -np.inf)
    face = np.full(size * size, -1, np.int64)
    barycentric = np.zeros((size * size, 3))
    corners = screen[faces]  # (F,3,3): per corner x, y, depth
    low = np.ceil(corners[:, :, :2].min(axis=1)).clip(0, size).astype(np.int64)
    high = np.floor(corners[:, :, :2].max(axis=1)).clip(-1, size - 1).astype(np.int64)
    extent = (high - low + 1).clip(min=0)
    area = edge(corners[:, 0], corners[:, 1], corners[:, 2])
    tests = np.where(np.abs(area) > 1e-12, extent[:, 0] * extent[:, 1], 0)  # edge-on faces cover nothing
    for triangle, point in candidates(low, extent[:, 0], tests):
        a, b, c = corners[triangle, 0], corners[triangle, 1], corners[triangle, 2]
        weights = np.stack([edge(b, c, point), edge(c, a, point), edge(a, b, point)], axis=1)
        weights /= area[triangle, None]
        inside = (weights >= 0).all(axis=1)
        triangle, point, weights = triangle[inside], point[inside], weights[inside]
        z = (weights * corners[triangle, :, 2]).sum(axis=1)
        pixel = point[:, 1] * size + point[:, 0]
        # Each pixel's nearest fragment: sort by pixel then nearest first, keep each pixel's first.
        order = np.lexsort((-z, pixel))
        nearest = order[np.unique(pixel[order], return_index=True)[1]]
        closer = nearest[z[nearest] > depth[pixel[nearest]]]
        target = pixel[closer]
        depth[target], face[target], barycentric[target] = z[closer], triangle[closer], weights[closer]
    return face, barycentric


def candidates(
    low: np.ndarray, width: np.ndarray, tests: np.ndarray
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Chunks of (triangle, pixel `(x,y)`): triangle t's `tests[t]` pixels, in rows of `width[t]` from `low[t]`."""
    ends = np.cumsum(tests)
    total = int(ends[-1]) if len(ends) else 0
    starts = np.unique(np.searchsorted(ends, np.arange(0, total, FRAGMENTS_PER_CHUNK), "right"))
    for first, last in zip(starts, np.append(starts[1:], len(tests))):
        count = tests[first:last]
        triangle = np.repeat(np.arange(first, last), count)
        offset = np.arange(len(triangle)) - np.repeat(np.cumsum(count) - count, count)  # within its box
        row, column = np.divmod(offset, width[triangle])
        yield triangle, low[triangle] + np.stack([column, row], axis=1)


def edge(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Twice the signed area of (a, b, p) in the first two coordinates: which side of a->b p lies on."""
    ab, ap = b[..., :2] - a[..., :2], p[..., :2] - a[..., :2]
    return ab[..., 0] * ap[..., 1] - ab[..., 1] * ap[..., 0]


def draw_skeleton(draw: ImageDraw.ImageDraw, joints: np.ndarray, parents: np.ndarray, size: int) -> None:
    """Bones as haloed lines parent -> child, joints as white dots, the root larger and dark; over everything."""
    line = max(1, round(size / 200))
    radius = max(2, round(size / 120))
    points = [tuple(p) for p in joints.tolist()]
    for child, parent in enumerate(parents.tolist()):
        if parent >= 0:
            draw.line([points[parent], points[child]], fill=HALO, width=line + 2)
    for child, parent in enumerate(parents.tolist()):
        if parent >= 0:
            draw.line([points[parent], points[child]], fill=BONE, width=line)
    for joint in np.argsort(parents < 0, kind="stable"):  # the root last, so no joint hides it
        (x, y), root = points[joint], parents[joint] < 0
        r = 1.6 * radius if root else radius
        fill, outline = (BONE, HALO) if root else (JOINT, BONE)
        draw.ellipse([x - r, y - r, x + r, y + r], fill=fill, outline=outline, width=max(1, line // 2))
