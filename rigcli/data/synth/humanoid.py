"""A T-posed humanoid skeleton with limb radii: the seed of the procedural character generator."""

from __future__ import annotations

import numpy as np

from rigcli.rig import Skeleton

# name, parent, position (metres, Y up, facing +Z), radius at the joint
_LEFT_SIDE = [
    ("shoulder", "chest", (0.17, 1.42, 0.0), 0.055),
    ("elbow", "shoulder", (0.44, 1.42, 0.0), 0.042),
    ("wrist", "elbow", (0.68, 1.42, 0.0), 0.034),
    ("hand", "wrist", (0.80, 1.42, 0.0), 0.030),
    ("hip", "hips", (0.10, 0.92, 0.0), 0.085),
    ("knee", "hip", (0.11, 0.50, 0.0), 0.058),
    ("ankle", "knee", (0.11, 0.09, 0.0), 0.042),
    ("toe", "ankle", (0.11, 0.04, 0.15), 0.035),
]
_CENTRE = [
    ("hips", None, (0.0, 0.95, 0.0), 0.13),
    ("spine", "hips", (0.0, 1.13, 0.0), 0.12),
    ("chest", "spine", (0.0, 1.33, 0.0), 0.14),
    ("neck", "chest", (0.0, 1.52, 0.0), 0.05),
    ("head", "neck", (0.0, 1.62, 0.0), 0.10),
    ("head_top", "head", (0.0, 1.78, 0.0), 0.08),
]


def humanoid(height: float = 1.7) -> tuple[Skeleton, np.ndarray]:
    """The skeleton scaled to `height` and the radius `(J,)` of the body around each joint."""
    table = list(_CENTRE)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        for name, parent, (x, y, z), radius in _LEFT_SIDE:
            parent = parent if parent in ("chest", "hips") else f"{side}_{parent}"
            table.append((f"{side}_{name}", parent, (sign * x, y, z), radius))
    names = [row[0] for row in table]
    parents = [names.index(row[1]) if row[1] else -1 for row in table]
    scale = height / 1.78
    joints = np.array([row[2] for row in table]) * scale
    radii = np.array([row[3] for row in table]) * scale
    return Skeleton(joints, parents, names), radii
