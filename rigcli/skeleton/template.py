"""Mixamo's humanoid skeleton (`rig --template mixamo`): its joints, names and hierarchy, placed in
the mesh's frame at the landmarks the landmark finder finds (landmarks.py), so that motion made
for Mixamo's rigs plays on it as it is.

Each left and right pair is made mirror images, as Mixamo's rigs are. The spine's two lower joints
divide the way from the hips to the chest's top in three; the top of the head and the tips of the
toes, which no curve joint reaches, are where the mesh ends above the head and ahead of each toe.
"""

from __future__ import annotations

import numpy as np

from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import from_paper_frame
from rigcli.skeleton.generate import selector_inputs
from rigcli.skeleton.landmarks import LANDMARKS, LandmarkFinder, mirrored_pairs, sided
from rigcli.skeleton.names import PREFIX, SIDES
from rigcli.skeleton.select import Selector, joint_inputs

ARM = ("Shoulder", "Arm", "ForeArm", "Hand")  # hanging from Spine2
LEG = ("UpLeg", "Leg", "Foot", "ToeBase", "Toe_End")  # hanging from Hips
# Each joint's role and its parent's, parents first.
TEMPLATE = (
    ("Hips", None), ("Spine", "Hips"), ("Spine1", "Spine"), ("Spine2", "Spine1"), ("Neck", "Spine2"),
    ("Head", "Neck"), ("HeadTop_End", "Head"),
    *((side + part, side + ARM[i - 1] if i else "Spine2") for side in SIDES for i, part in enumerate(ARM)),
    *((side + part, side + LEG[i - 1] if i else "Hips") for side in SIDES for i, part in enumerate(LEG)),
)
ROLES = tuple(role for role, _ in TEMPLATE)
LEVEL = np.array([1.0, 0.0, 1.0])  # keeps the horizontal part of a Y-up direction
FRONT = np.array([0.0, 0.0, 1.0])  # where a humanoid faces, as names.py reads it


def mixamo_skeleton(landmarks: dict[str, np.ndarray], vertices: np.ndarray) -> Skeleton:
    """Mixamo's skeleton at `landmarks` (role -> position, in the mesh's frame, each side's
    where `sided` puts it), kept within the mesh `vertices`' `(V,3)` bounds and finished to them."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    at = {role: np.clip(position, low, high) for role, position in landmarks.items()}  # no foot below the ground
    hips, chest = at["Hips"], at["Spine2"]
    at["Spine"], at["Spine1"] = hips + (chest - hips) / 3, hips + 2 * (chest - hips) / 3
    at["HeadTop_End"] = head_top(at["Head"], at["Neck"], vertices)
    for side in SIDES:
        at[side + "Toe_End"] = toe_end(at[side + "ToeBase"], at[side + "Foot"], vertices)
    index = {role: i for i, role in enumerate(ROLES)}
    parents = np.array([index[parent] if parent else -1 for _, parent in TEMPLATE])
    return Skeleton(np.array([at[role] for role in ROLES]), parents, tuple(PREFIX + role for role in ROLES))


def head_top(head: np.ndarray, neck: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Above `head`, the highest point of the mesh within a neck's length of the vertical through it
    (or a neck's length above the head where the mesh has none above it)."""
    reach = max(float(np.linalg.norm(head - neck)), 1e-9)
    near = vertices[np.linalg.norm((vertices - head) * LEVEL, axis=1) <= reach, 1]
    top = near.max() if len(near) and near.max() > head[1] else head[1] + reach
    return np.array([head[0], top, head[2]])


def toe_end(toe: np.ndarray, foot: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Ahead of `toe`, the way from the ankle `foot` along the ground (else the front), as far as
    the mesh within a foot's length of the toe reaches; a quarter of the foot at least."""
    length = max(float(np.linalg.norm(toe - foot)), 1e-9)
    ahead = (toe - foot) * LEVEL
    ahead = ahead / np.linalg.norm(ahead) if np.linalg.norm(ahead) > 0.1 * length else FRONT
    near = vertices[np.linalg.norm(vertices - toe, axis=1) <= length]
    reach = max(float(((near - toe) @ ahead).max()) if len(near) else 0.0, 0.25 * length)
    return toe + reach * ahead


def humanoid_states(
    mesh: Mesh, selector: Selector, seed: int = 0, points: tuple | None = None, solid: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray, UnitCube]:
    """What the landmark finder reads of `mesh`: its curve joints' selector states `(J,width)`, the
    joints `(J,3)` in the paper's frame, and the unit cube that maps them back (see `selector_inputs`)."""
    cloud, curve, cube = selector_inputs(mesh, selector.config.points, seed, points, solid)
    return selector.hidden(*joint_inputs(selector, curve, cloud, seed)), curve.joints, cube


def placed_template(mesh: Mesh, finder: LandmarkFinder, hidden: np.ndarray, joints: np.ndarray, cube: UnitCube) -> Skeleton:
    """Mixamo's skeleton of `mesh` at the landmarks `finder` reads from `humanoid_states`."""
    landmarks = mirrored_pairs(sided(cube.invert(from_paper_frame(finder.positions(hidden, joints)))))
    return mixamo_skeleton(dict(zip(LANDMARKS, landmarks)), mesh.vertices)
