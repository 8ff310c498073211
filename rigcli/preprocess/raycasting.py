"""open3d's ray-casting scene, the distances and closest points to a mesh's triangles that the remesh
and the proxy's weights need, with open3d imported without its viewers."""

from __future__ import annotations

import sys
import types

import numpy as np


def open3d() -> types.ModuleType:
    """The open3d package. Its `__init__` imports `open3d.visualization`, whose web viewer imports
    dash and plotly, which take longer than the ray casting itself; rigcli never shows anything, so
    a placeholder stands in while open3d loads, and a later `import open3d.visualization` still
    gets the real one."""
    if "open3d" in sys.modules:
        return sys.modules["open3d"]
    placeholder = types.ModuleType("open3d.visualization")
    sys.modules["open3d.visualization"] = placeholder
    try:
        import open3d
    finally:
        if sys.modules.get("open3d.visualization") is placeholder:
            del sys.modules["open3d.visualization"]
    if getattr(open3d, "visualization", None) is placeholder:
        del open3d.visualization
    return open3d


def scene(vertices: np.ndarray, faces: np.ndarray):
    """An open3d `RaycastingScene` of the triangles `vertices` `(V,3)`, `faces` `(F,3)` (held in float32)."""
    o3d = open3d()
    triangles = o3d.t.geometry.RaycastingScene()
    triangles.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)))
    return triangles


def points(array: np.ndarray):
    """Query points `(N,3)` as the open3d tensor a scene takes."""
    return open3d().core.Tensor(np.ascontiguousarray(array, np.float32))
