"""Mixamo's humanoid skeleton (`rig --template mixamo`): its joints, names and hierarchy, placed in
the mesh's frame at the landmarks the landmark finder finds (landmarks.py), so that motion made
for Mixamo's rigs plays on it as it is.

Each left and right pair is made mirror images, as Mixamo's rigs are. The spine's two lower joints
divide the way from the hips to the chest's top in three; the top of the head and the tips of the
toes, which no curve joint reaches, are where the mesh ends above the head and ahead of each toe.
What the template does not reach of the generated skeleton (a tail, wings, a cape) joins it as
chains below the template joint nearest where each part leaves the body, named after that joint.
"""

from __future__ import annotations

import numpy as np

from rigcli.geometry import bone_segments, point_segment_distances, segment_fractions
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import from_paper_frame
from rigcli.skeleton.generate import learned_skeleton
from rigcli.skeleton.landmarks import LANDMARKS, LandmarkFinder, mirrored_pairs, sided
from rigcli.skeleton.names import PREFIX, SIDES
from rigcli.skeleton.select import Selector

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
EXTRA_REACH = 0.1  # of the diagonal: generated joints farther from every template bone are an extra part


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


def with_extra_parts(template: Skeleton, generated: Skeleton, reach: float) -> Skeleton:
    """`template` with the joints of `generated` (in its frame) farther than `reach` from all its
    bones, as chains: each part's first joint hangs from the template joint nearest the generated
    joint it grew from (`nearest_joint`), and its joints are named after that one (`mixamorig:Hips_Extra1_1`, `_2`, ...)."""
    far = point_segment_distances(generated.joints, bone_segments(template)) > reach
    joints, parents, names = list(template.joints), list(template.parents), list(template.names)
    placed: dict[int, tuple[int, str]] = {}  # generated joint -> its index and its part's name
    sizes: dict[str, int] = {}  # part -> joints so far
    parts: dict[int, int] = {}  # template joint -> parts hanging from it
    for joint in generated.topological_order().tolist():
        if not far[joint]:
            continue
        above = int(generated.parents[joint])
        if above >= 0 and far[above]:
            parent, part = placed[above]
        else:
            parent = nearest_joint(template, generated.joints[above if above >= 0 else joint])
            parts[parent] = parts.get(parent, 0) + 1
            part = f"{template.names[parent]}_Extra{parts[parent]}"
        sizes[part] = sizes.get(part, 0) + 1
        placed[joint] = (len(joints), part)
        joints.append(generated.joints[joint])
        parents.append(parent)
        names.append(f"{part}_{sizes[part]}")
    return Skeleton(np.array(joints), np.array(parents), tuple(names))


def nearest_joint(skeleton: Skeleton, point: np.ndarray) -> int:
    """The joint at the nearer end of `skeleton`'s bone nearest `point` (the hips, not a thigh, for
    where a tail leaves the body; the hand for a finger beyond it)."""
    segments = skeleton.joints[skeleton.bones]
    along = segment_fractions(point[None], segments)[0]
    nearest = int(np.linalg.norm(segments[:, 0] + along[:, None] * (segments[:, 1] - segments[:, 0]) - point, axis=1).argmin())
    return int(skeleton.bones[nearest, int(along[nearest] > 0.5)])


def placed_template(mesh: Mesh, selector: Selector, finder: LandmarkFinder,
                    states: tuple[np.ndarray, Skeleton, UnitCube]) -> Skeleton:
    """Mixamo's skeleton of `mesh` at the landmarks `finder` reads from its `selector_states`, with
    the parts of the selector's skeleton it does not reach."""
    hidden, curve, cube = states
    landmarks = mirrored_pairs(sided(cube.invert(from_paper_frame(finder.positions(hidden, curve.joints)))))
    template = mixamo_skeleton(dict(zip(LANDMARKS, landmarks)), mesh.vertices)
    generated = learned_skeleton(selector, states)
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    return with_extra_parts(template, generated, EXTRA_REACH * diagonal)
