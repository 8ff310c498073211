"""Mixamo's humanoid skeleton (`rig --template mixamo`): its joints, names and hierarchy, placed in
the mesh's frame at the landmarks the landmark finder finds (landmarks.py), so that motion made
for Mixamo's rigs plays on it as it is.

Each left and right pair of landmarks is made mirror images, as Mixamo's rigs are. The spine's two lower joints
divide the way from the hips to the chest's top in three; the top of the head and the tips of the
toes, which no curve joint reaches, are where the mesh ends above the head and ahead of each toe.
What the template does not reach of the generated skeleton (a tail, wings, a cape) joins it as
chains below the template joint nearest where each part leaves the body, named after that joint.
Hands with separable fingers get Mixamo's fingers, read from the mesh: the pieces of it beyond the
palm that end within a hand's reach.
"""

from __future__ import annotations

import numpy as np

from rigcli.geometry import bone_segments, nearest_segments, point_segment_distances, unit
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import from_paper_frame
from rigcli.skeleton.generate import at_own_turn, learned_skeleton
from rigcli.skeleton.landmark_surface import mesh_frame_points
from rigcli.skeleton.landmarks import LANDMARKS, LandmarkFinder, left_axis, mirrored_pairs, sided
from rigcli.skeleton.names import PREFIX, SIDES
from rigcli.skeleton.select import Selector
from rigcli.skinning.parts import connected_parts, weld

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
FRONT = np.array([0.0, 0.0, 1.0])  # where a humanoid faces, as names.py reads it, unless it stands sideways
UP = np.array([0.0, 1.0, 0.0])
EXTRA_REACH = 0.1  # of the diagonal: generated joints farther from every template bone are an extra part
FINGERS = ("Thumb", "Index", "Middle", "Ring", "Pinky")  # Mixamo's, each 1..3 and a tip, 4
HAND_REACH = 1.5  # of the forearm's length: how far from the wrist a finger may end
THUMB_REACH = 0.7  # of the other fingers' median: a thumb leaves nearer the wrist than this
PALMS = np.linspace(0.2, 1.0, 9)  # of the forearm's length: the palm sizes tried, where the fingers part


def mixamo_skeleton(landmarks: dict[str, np.ndarray], vertices: np.ndarray, front: np.ndarray = FRONT) -> Skeleton:
    """Mixamo's skeleton at `landmarks` (role -> position, in the mesh's frame, each side's
    where `sided` puts it), kept within the mesh `vertices`' `(V,3)` bounds and finished to them;
    `front`: the way the body faces."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    at = {role: np.clip(position, low, high) for role, position in landmarks.items()}  # no foot below the ground
    hips, chest = at["Hips"], at["Spine2"]
    at["Spine"], at["Spine1"] = hips + (chest - hips) / 3, hips + 2 * (chest - hips) / 3
    at["HeadTop_End"] = head_top(at["Head"], at["Neck"], vertices)
    for side in SIDES:
        at[side + "Toe_End"] = toe_end(at[side + "ToeBase"], at[side + "Foot"], vertices, front)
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


def toe_end(toe: np.ndarray, foot: np.ndarray, vertices: np.ndarray, front: np.ndarray = FRONT) -> np.ndarray:
    """Ahead of `toe`, the way from the ankle `foot` along the ground (else the front), as far as
    the mesh within a foot's length of the toe reaches; a quarter of the foot at least."""
    length = max(float(np.linalg.norm(toe - foot)), 1e-9)
    ahead = (toe - foot) * LEVEL
    ahead = ahead / np.linalg.norm(ahead) if np.linalg.norm(ahead) > 0.1 * length else front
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
    closest, along, _ = nearest_segments(point[None], skeleton.joints[skeleton.bones])
    return int(skeleton.bones[closest[0], int(along[0] > 0.5)])


def with_fingers(template: Skeleton, vertices: np.ndarray, faces: np.ndarray, front: np.ndarray = FRONT) -> Skeleton:
    """`template` with Mixamo's fingers (`mixamorig:LeftHandThumb1`..`4`, `Index`, ...) below each
    hand whose mesh (`vertices`, `faces`) has 3 to 5 separable fingers, the body facing `front`;
    other hands are left as they are."""
    vertex_of = weld(vertices)[1]
    welded = vertices[np.unique(vertex_of, return_index=True)[1]]  # one vertex of each point, in the mesh's frame
    faces = vertex_of[faces]
    at = dict(zip(template.names, template.joints))
    joints, parents, names = list(template.joints), list(template.parents), list(template.names)
    for side in SIDES:
        hand = PREFIX + side + "Hand"
        chains = finger_chains(at[hand], at[PREFIX + side + "ForeArm"], welded, faces, front)
        for finger, chain in chains.items():
            for i, joint in enumerate(chain):
                parents.append(names.index(hand) if i == 0 else len(joints) - 1)
                joints.append(joint)
                names.append(f"{hand}{finger}{i + 1}")
    return Skeleton(np.array(joints), np.array(parents), tuple(names))


def finger_chains(hand: np.ndarray, forearm: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                  front: np.ndarray = FRONT) -> dict[str, np.ndarray]:
    """Finger (`FINGERS`) -> four joints, knuckle to tip, along each separable finger
    (`finger_pieces`) of the hand at `hand` (the wrist), named by `finger_names` as seen by a body
    facing `front`; none unless there are 3 to 5."""
    pieces = finger_pieces(hand, forearm, vertices, faces)
    if not 3 <= len(pieces) <= len(FINGERS):  # two pieces are a mitten and its thumb
        return {}
    chains = [finger_curve(vertices[piece], hand) for piece in pieces]
    centres = np.array([chain.mean(axis=0) - hand for chain in chains])
    named = dict(zip(finger_names(centres @ unit(hand - forearm), centres @ front), chains))
    return {finger: named[finger] for finger in FINGERS if finger in named}


def finger_pieces(hand: np.ndarray, forearm: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    """The vertices of each finger of the hand at `hand`, its forearm's elbow at `forearm`.

    A finger is a piece of the surface beyond a sphere round the wrist (the palm) that joins the
    palm and ends within a hand's reach. Fingers part at different palm sizes (the thumb leaves
    nearest the wrist, fused fingers part farther out), so each is the largest piece, over the palm
    sizes tried, that holds the tip of one finger and no other's."""
    length = float(np.linalg.norm(hand - forearm))
    along = unit(hand - forearm)
    distance = np.linalg.norm(vertices - hand, axis=1)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    pieces: set[frozenset[int]] = set()
    for palm in PALMS * length:
        shell = (distance > palm) & (distance <= HAND_REACH * length)
        part = connected_parts(faces[shell[faces].all(axis=1)], len(vertices))
        leaving = edges[shell[edges[:, 0]] & ~shell[edges[:, 1]]]
        ends_out = set(part[leaving[distance[leaving[:, 1]] > palm, 0]].tolist())
        joins_palm = set(part[leaving[distance[leaving[:, 1]] <= palm, 0]].tolist())
        for label in joins_palm - ends_out:
            piece = np.flatnonzero(shell & (part == label))
            long_enough = distance[piece].max() - palm > 0.1 * length  # not a knuckle's bump
            if long_enough and (vertices[piece].mean(axis=0) - hand) @ along > 0:
                pieces.add(frozenset(piece.tolist()))
    tips = [piece for piece in pieces if not any(other < piece for other in pieces)]
    fingers = []
    for tip in tips:
        alone = [piece for piece in pieces if tip <= piece and not any(other <= piece for other in tips if other is not tip)]
        fingers.append(np.array(sorted(max(alone, key=len))))
    return fingers


def finger_names(reach: np.ndarray, front: np.ndarray) -> list[str]:
    """The names of fingers whose middles lie `reach` beyond the wrist along the forearm and
    `front` ahead of it: the thumb the one forward and nearest the wrist, where one leaves the hand
    much nearer the wrist than the others; the others in order across the palm from the front,
    a gap twice the narrowest between two of them where a finger did not part."""
    thumb = int((front - reach).argmax())
    others = np.delete(np.arange(len(reach)), thumb)
    if len(reach) < len(FINGERS) and reach[thumb] > THUMB_REACH * np.median(reach[others]):
        thumb, others = None, np.arange(len(reach))
    others = others[np.argsort(-front[others])]
    slots = np.arange(len(others))
    gaps = -np.diff(front[others])
    if len(others) >= 3 and gaps.min() > 0:
        spaced = np.concatenate([[0], np.cumsum(np.round(gaps / gaps.min()))]).astype(int)
        slots = spaced if spaced[-1] < len(FINGERS) - 1 else slots
    names = dict(zip(others.tolist(), (FINGERS[1 + slot] for slot in slots)))
    if thumb is not None:
        names[thumb] = FINGERS[0]
    return [names[i] for i in range(len(reach))]


def finger_curve(points: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """Four points (Mixamo's joints 1..3 and the tip) evenly along a finger's `points`, from where it leaves the palm to its tip:
    the middles of its slices by distance from the wrist, then its farthest point."""
    distance = np.linalg.norm(points - hand, axis=1)
    slices = np.minimum((8 * (distance - distance.min()) / max(np.ptp(distance), 1e-12)).astype(int), 7)
    curve = np.array([points[slices == i].mean(axis=0) for i in np.unique(slices)] + [points[distance.argmax()]])
    steps = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    wanted = np.linspace(0.0, steps[-1], 4)
    return np.stack([np.interp(wanted, steps, curve[:, axis]) for axis in range(3)], axis=1)


def placed_template(mesh: Mesh, selector: Selector, finder: LandmarkFinder,
                    states: tuple[np.ndarray, Skeleton, UnitCube], cloud: np.ndarray) -> Skeleton:
    """Mixamo's skeleton of `mesh` at the landmarks `finder` reads from its `turned_selector_states`
    and the surface points `cloud` `(N,6)` they were read from (in their unit cube, in random order),
    with the fingers its hands have apart and the parts of the selector's skeleton (read at the
    mesh's own turn) it does not reach."""
    hidden, curve, cube = states
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    landmarks = sided(cube.invert(from_paper_frame(finder.positions_over_turns(hidden, curve.joints))))
    if finder.surface is not None:
        landmarks = finder.surface.refined(landmarks, mesh_frame_points(cloud, cube, finder.surface.config.points))
    landmarks = mirrored_pairs(landmarks)
    front = np.cross(left_axis(landmarks), UP)  # +Z for a humanoid whose left is +X
    template = mixamo_skeleton(dict(zip(LANDMARKS, landmarks)), mesh.vertices, front)
    template = with_fingers(template, mesh.vertices, mesh.faces, front)
    generated = learned_skeleton(selector, at_own_turn(states))
    return with_extra_parts(template, generated, EXTRA_REACH * diagonal)
