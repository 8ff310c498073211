"""Procedural animals: quadrupeds, birds, aquatic animals, serpents and arthropods.

Each generator rigs its animal the way an artist would (root at the pelvis or body centre, joints
at the articulation centres inside the body, named for what they are) and dresses the skeleton in
shapes owned by its joints. Proportions, lengths, thicknesses and counts vary continuously.
Models are built about a metre long, facing +Z with Y up and feet on Y = 0; `finish` places them.

Three helpers carry all the structure: `limb` (a named chain ending in a tip), `chain` (a numbered
chain spaced along a curve) and `fin` (a limb whose segments carry flat vanes: wings, fins, ears).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rigcli.data.synth.body import Capsule, Ellipsoid, Shape, FlatEllipsoid
from rigcli.data.synth.draft import Draft, SkeletonBuilder
from rigcli.geometry import unit

SIDES = (("left", 1.0), ("right", -1.0))  # a model facing +Z has its left side at +X
RIGHT = np.array([1.0, 0.0, 0.0])  # the side axis, towards the model's left
UP = np.array([0.0, 1.0, 0.0])
FORWARD = np.array([0.0, 0.0, 1.0])


def mirror(points: np.ndarray, sign: float) -> np.ndarray:
    """`points` built for the left side, moved to the side `sign` (+1 left, -1 right)."""
    return np.asarray(points, np.float64) * np.array([sign, 1.0, 1.0])


def frame(axis: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """A rotation whose columns are `axis`, the part of `toward` across it, and their normal."""
    a = unit(axis)
    b = unit(toward - (toward @ a) * a)
    return np.column_stack([a, b, np.cross(a, b)])


def along(path: np.ndarray, count: int) -> np.ndarray:
    """`count` points evenly spaced by arc length along the polyline `path`, both ends included."""
    path = np.asarray(path, np.float64)
    distance = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    targets = np.linspace(0.0, distance[-1], count)
    return np.stack([np.interp(targets, distance, path[:, k]) for k in range(3)], axis=1)


def arc(
    start: np.ndarray, direction: np.ndarray, length: float, bend: np.ndarray, samples: int = 33
) -> np.ndarray:
    """A polyline `length` long from `start` along `direction`, turning steadily by the rotation
    vector `bend` (its norm is the whole turn in radians): a curling tail, neck or tentacle."""
    turns = Rotation.from_rotvec(np.outer(np.arange(samples - 1), bend) / (samples - 1))
    steps = turns.apply(unit(direction)) * length / (samples - 1)
    return np.vstack([start, start + np.cumsum(steps, axis=0)])


def limb(
    builder: SkeletonBuilder, names: list[str], parent: int, points: np.ndarray, radii: np.ndarray
) -> tuple[list[int], list[Shape]]:
    """Joints `names` at all but the last of `points`, each the child of the one before.

    The last point is the tip: the last joint owns the capsule out to it, as an artist's end bone
    owns the end of a tail or a paw. `radii` gives the body radius at every point.
    """
    joints = []
    for name, point, radius in zip(names, points[:-1], radii[:-1]):
        parent = builder.add(name, parent, point, radius)
        joints.append(parent)
    return joints, [Capsule(joints[-1], points[-2], points[-1], float(radii[-2]), float(radii[-1]))]


def chain(
    builder: SkeletonBuilder,
    name: str,
    parent: int,
    path: np.ndarray,
    count: int,
    radius_start: float,
    radius_end: float,
) -> tuple[list[int], list[Shape]]:
    """`count` joints `name1, name2, ...` evenly along `path`, tapering; the path's end is the tip."""
    names = [f"{name}{i + 1}" for i in range(count)]
    return limb(
        builder, names, parent, along(path, count + 1), np.linspace(radius_start, radius_end, count + 1)
    )


def vane(
    joint: int,
    start: np.ndarray,
    end: np.ndarray,
    width: float,
    toward: np.ndarray,
    thickness: float,
    shift: float = 0.5,
) -> FlatEllipsoid:
    """A flat ellipsoid along start -> end reaching `width` towards `toward` (shifted that way by
    `shift` widths) and `thickness` thin: a feather, a fin ray, an ear, a wing membrane."""
    rotation = frame(end - start, np.asarray(toward, np.float64))
    center = (start + end) / 2 + rotation[:, 1] * width * shift
    return FlatEllipsoid(
        joint, center, np.array([0.6 * np.linalg.norm(end - start), width, thickness]), rotation
    )


def fin(
    builder: SkeletonBuilder,
    names: list[str],
    parent: int,
    points: np.ndarray,
    radii: np.ndarray,
    widths: np.ndarray,
    toward: np.ndarray,
    thickness: float,
    shift: float = 0.5,
) -> tuple[list[int], list[Shape]]:
    """A `limb` whose every segment also carries a `vane` of its width: wings, fins, ears, tails."""
    joints, shapes = limb(builder, names, parent, points, radii)
    vanes = [
        vane(joint, a, b, width, toward, thickness, shift)
        for joint, a, b, width in zip(joints, points[:-1], points[1:], widths)
    ]
    return joints, shapes + vanes


def cone(joint: int, base: np.ndarray, direction: np.ndarray, length: float, radius: float) -> Capsule:
    """A pointed capsule: a horn, spike, claw or stinger."""
    return Capsule(
        joint, np.asarray(base, np.float64), base + unit(direction) * length, radius, 0.15 * radius
    )


def horn(
    joint: int, base: np.ndarray, direction: np.ndarray, length: float, radius: float, curl: np.ndarray
) -> list[Shape]:
    """A curved tapering horn, antler beam or tusk of three capsules along an `arc`."""
    points = along(arc(base, direction, length, curl), 4)
    radii = radius * np.array([1.0, 0.7, 0.45, 0.15])
    return [
        Capsule(joint, a, b, ra, rb) for a, b, ra, rb in zip(points[:-1], points[1:], radii[:-1], radii[1:])
    ]


def spikes(builder: SkeletonBuilder, joints: list[int], height: float) -> list[Shape]:
    """A ridge of spikes, one on each of `joints`, standing up out of the body."""
    shapes = []
    for joint in joints:
        base = builder.positions[joint] + UP * 0.6 * builder.radii[joint]
        shapes.append(cone(joint, base, UP, height * builder.radii[joint], 0.35 * builder.radii[joint]))
    return shapes


def head(
    builder: SkeletonBuilder,
    parent: int,
    position: np.ndarray,
    forward: np.ndarray,
    size: float,
    snout: float,
    taper: float,
    jaw: bool,
) -> tuple[int, list[Shape]]:
    """A head joint at the base of the skull: a cranium `size` long, a snout or beak `snout` long
    narrowing to `taper` of its base, and optionally a jaw joint at the hinge owning the lower jaw."""
    rotation = frame(forward, UP)
    ahead, up = rotation[:, 0], rotation[:, 1]
    joint = builder.add("head", parent, position, 0.5 * size)
    muzzle = position + ahead * 0.5 * size
    shapes: list[Shape] = [
        Ellipsoid(joint, position + ahead * 0.3 * size, size * np.array([0.75, 0.65, 0.6]), rotation),
        Capsule(joint, muzzle, muzzle + ahead * snout - up * 0.1 * snout, 0.45 * size, 0.45 * size * taper),
    ]
    if jaw:
        hinge = position + ahead * 0.2 * size - up * 0.3 * size
        lower = builder.add("jaw", joint, hinge, 0.3 * size)
        chin = muzzle + ahead * 0.9 * snout - up * (0.3 * size + 0.1 * snout)
        shapes.append(Capsule(lower, hinge, chin, 0.3 * size, 0.35 * size * taper))
    return joint, shapes


def torso(builder: SkeletonBuilder, points: np.ndarray, radii: np.ndarray) -> list[int]:
    """The root `pelvis` at the first point, `spine1, spine2, ...` between, and `chest` at the last."""
    root = builder.add("pelvis", None, points[0], radii[0])
    joints = [root] + builder.chain("spine", root, points[1:-1], radii[1:-1])
    return joints + [builder.add("chest", joints[-1], points[-1], radii[-1])]


def sample_quadruped(rng: np.random.Generator) -> Draft:
    """Dogs, cats, horses, bears, giraffes, lizards and crocodiles, tortoises, and winged dragons."""
    builder = SkeletonBuilder()
    sprawled = rng.random() < 0.25  # lizards, crocodiles, tortoises: low body, legs out to the side
    dragon = rng.random() < 0.12
    giraffe = not sprawled and rng.random() < 0.1
    length = rng.uniform(0.7, 1.2)  # pelvis to chest
    girth = length * rng.uniform(0.14, 0.26)  # torso radius
    legs = girth * rng.uniform(0.3, 0.6) if sprawled else length * rng.uniform(0.35, 1.1)
    height = girth + legs

    pelvis = np.array([0.0, height, -length / 2])
    spine_path = arc(pelvis, [0.0, rng.uniform(-0.15, 0.2), 1.0], length, [-rng.uniform(0.0, 0.4), 0.0, 0.0])
    spine_points = along(spine_path, int(rng.integers(2, 6)))
    belly = 1.0 + rng.uniform(0.0, 0.3) * np.sin(np.linspace(0.0, np.pi, len(spine_points)))
    spine = torso(builder, spine_points, girth * belly)
    root, chest = spine[0], spine_points[-1]
    shapes: list[Shape] = [
        Ellipsoid(root, pelvis - FORWARD * 0.1 * girth, girth * np.array([1.0, 0.95, 1.1]), np.eye(3)),
        Ellipsoid(spine[-1], chest, girth * np.array([1.05, rng.uniform(1.0, 1.3), 1.2]), np.eye(3)),
    ]

    thickness = girth * rng.uniform(0.3, 0.55)  # leg radius at the hip
    parts = {"hind": ("hip", "knee", "ankle", "toe"), "front": ("shoulder", "elbow", "wrist", "toe")}
    for row, top_joint, top, bend in (("hind", root, pelvis, 1.0), ("front", spine[-1], chest, -1.0)):
        count = int(rng.integers(3, 5))
        foot = girth * rng.uniform(0.3, 0.8)
        if sprawled:
            hip = top + [0.6 * girth, -0.25 * girth, 0.0]
            reach = girth * rng.uniform(0.8, 1.4)
            knee = hip + [reach, rng.uniform(-0.1, 0.2) * reach, -0.2 * bend * reach]
            ankle = np.array([knee[0] + 0.15 * reach, 0.5 * thickness, knee[2]])
        else:
            hip = top + [0.55 * girth, -0.3 * girth, 0.0]
            ankle_height = hip[1] * rng.uniform(0.08, 0.3)
            knee = hip + [
                0.0,
                -(hip[1] - ankle_height) * rng.uniform(0.4, 0.55),
                bend * hip[1] * rng.uniform(0.03, 0.15),
            ]
            ankle = np.array([hip[0], ankle_height, knee[2] - bend * hip[1] * rng.uniform(0.05, 0.15)])
        toe = np.array([ankle[0], 0.3 * thickness, ankle[2] + 0.5 * foot])
        tip = toe + [0.0, 0.0, 0.5 * foot]
        points = np.array([hip, knee, ankle, toe, tip] if count == 4 else [hip, knee, ankle, tip])
        radii = thickness * np.linspace(1.0, 0.45, len(points))
        for side, sign in SIDES:
            names = [f"{row}_{side}_{part}" for part in parts[row][:count]]
            joints, leg_shapes = limb(builder, names, top_joint, mirror(points, sign), radii)
            shapes += leg_shapes
            if sprawled or dragon:  # claws on the paw
                for spread in (-0.4, 0.0, 0.4):
                    direction = mirror([spread, -0.3, 1.0], sign)
                    shapes.append(
                        cone(joints[-1], mirror(tip, sign), direction, 0.4 * foot, 0.25 * thickness)
                    )

    elevation = np.radians(
        rng.uniform(65, 80) if giraffe else rng.uniform(0, 20) if sprawled else rng.uniform(15, 55)
    )
    neck_length = length * (
        rng.uniform(1.0, 1.5) if giraffe else rng.uniform(0.1, 0.3) if sprawled else rng.uniform(0.2, 0.5)
    )
    neck_path = arc(
        chest + [0.0, 0.2 * girth, 0.6 * girth],
        [0.0, np.sin(elevation), np.cos(elevation)],
        neck_length,
        [rng.uniform(0.0, 0.8) * elevation, 0.0, 0.0],
    )
    neck, neck_shapes = chain(
        builder, "neck", spine[-1], neck_path, int(rng.integers(1, 5)), 0.6 * girth, 0.4 * girth
    )
    shapes += neck_shapes
    size = girth * rng.uniform(0.7, 1.1)
    snout = size * (rng.uniform(1.2, 2.5) if sprawled else rng.uniform(0.2, 1.2))
    skull, head_shapes = head(
        builder,
        neck[-1],
        neck_path[-1],
        [0.0, -rng.uniform(0.0, 0.5), 1.0],
        size,
        snout,
        rng.uniform(0.4, 0.9),
        jaw=rng.random() < 0.6,
    )
    shapes += head_shapes
    crown = neck_path[-1] + UP * 0.45 * size + FORWARD * 0.1 * size

    if not sprawled:  # ears: flaps facing forward, owned by the head or by ear joints of their own
        ear_joints = int(rng.integers(0, 3))
        ear_length = size * rng.uniform(0.4, 1.4)
        width = ear_length * rng.uniform(0.25, 0.4)
        for side, sign in SIDES:
            base = crown + mirror([0.35 * size, 0.0, 0.0], sign)
            tip = base + mirror(unit([0.5, 1.0, -0.3]), sign) * ear_length
            if ear_joints == 0:
                shapes.append(vane(skull, base, tip, width, RIGHT, 0.08 * size, shift=0.0))
            else:
                points = along([base, tip], ear_joints + 1)
                names = [f"{side}_ear{i + 1}" for i in range(ear_joints)]
                radii = np.linspace(0.12, 0.05, ear_joints + 1) * size
                shapes += fin(
                    builder, names, skull, points, radii, [width] * ear_joints, RIGHT, 0.08 * size, 0.0
                )[1]

    horns = 2 if dragon else int(rng.choice([0, 0, 1, 2]))  # none, antlers or horns
    curl, horn_length = [-rng.uniform(0.5, 2.0), 0.0, rng.uniform(-0.5, 0.5)], size * rng.uniform(0.5, 1.5)
    for side, sign in SIDES:
        if horns == 2:
            base = crown + mirror([0.2 * size, 0.0, 0.0], sign)
            shapes += horn(
                skull, base, mirror([0.4, 1.0, -0.6], sign), horn_length, 0.15 * size, mirror(curl, sign)
            )
        if horns == 2 and dragon:  # a second, swept-back pair
            base = crown + mirror([0.3 * size, -0.1 * size, -0.3 * size], sign)
            shapes += horn(
                skull, base, mirror([0.5, 0.3, -1.0], sign), size * 0.8, 0.12 * size, [-0.8, 0.0, 0.0]
            )
        if horns == 1 and not dragon:  # antlers: a beam with tines
            base = crown + mirror([0.25 * size, 0.0, 0.0], sign)
            beam = horn(skull, base, mirror([0.5, 1.0, -0.3], sign), size * 1.8, 0.1 * size, [-0.6, 0.0, 0.0])
            tines = [
                cone(skull, c.end, mirror([0.2, 1.0, 0.6], sign), 0.6 * size, 0.06 * size) for c in beam[:2]
            ]
            shapes += beam + tines

    tail_count = int(rng.integers(4, 9) if sprawled or dragon else rng.integers(0, 9))
    if tail_count:
        tail_length = length * (rng.uniform(0.8, 1.6) if sprawled or dragon else rng.uniform(0.2, 1.2))
        tail_path = arc(
            pelvis + [0.0, 0.1 * girth, -0.7 * girth],
            [0.0, rng.uniform(-0.5, 0.3), -1.0],
            tail_length,
            [rng.uniform(-0.5, 1.2), rng.uniform(-0.6, 0.6), 0.0],
        )
        base = 0.7 if sprawled or dragon else rng.uniform(0.2, 0.45)
        tail, tail_shapes = chain(builder, "tail", root, tail_path, tail_count, base * girth, 0.08 * girth)
        shapes += tail_shapes
    else:
        tail = []

    tags = ["animal", "reptile"] if sprawled else ["animal"]
    if dragon:
        tags.append("mythical creature")
        shapes += spikes(builder, spine + neck + tail, 0.8)
        span = length * rng.uniform(1.0, 1.8)
        wing = np.array(
            [[0.4, 0.7, -0.2], [0.35, 0.25, -0.1], [0.3, 0.05, 0.05], [0.2, -0.05, -0.15], [0.15, -0.1, -0.2]]
        )
        points = chest + girth * wing[:1] + np.cumsum(np.vstack([[0.0, 0.0, 0.0], span * wing[1:]]), axis=0)
        count = int(rng.integers(3, 5))
        points = np.vstack([points[:count], points[-1:]])
        widths = span * np.linspace(0.25, 0.12, count)
        for side, sign in SIDES:
            names = [f"{side}_wing{i + 1}" for i in range(count)]
            radii = girth * np.linspace(0.3, 0.08, count + 1)
            shapes += fin(
                builder, names, spine[-1], mirror(points, sign), radii, widths, -FORWARD - UP, 0.03 * span
            )[1]
    elif sprawled and rng.random() < 0.4:  # a tortoise shell, carried rigidly by the pelvis
        tags.append("shell")
        middle = (pelvis + chest) / 2 + UP * 0.4 * girth
        shapes.append(
            Ellipsoid(root, middle, np.array([1.7 * girth, 1.1 * girth, 0.5 * length + girth]), np.eye(3))
        )
    elif not sprawled and rng.random() < 0.3:  # a mane along the neck, or a saddle on the back
        if rng.random() < 0.5:
            ridge = [builder.positions[j] + UP * 0.5 * builder.radii[j] for j in neck] + [
                neck_path[-1] + UP * 0.4 * size
            ]
            shapes += [
                vane(j, a, b, 0.35 * girth, UP - FORWARD, 0.12 * girth)
                for j, a, b in zip(neck, ridge[:-1], ridge[1:])
            ]
        else:
            middle = spine[len(spine) // 2]
            seat = builder.positions[middle] + UP * 0.9 * builder.radii[middle]
            shapes.append(Ellipsoid(middle, seat, girth * np.array([0.8, 0.2, 0.7]), np.eye(3)))
    return Draft(builder.skeleton(), builder.capsules() + shapes, "quadruped", blend=0.25 * girth, tags=tags)


def sample_bird(rng: np.random.Generator) -> Draft:
    """Songbirds, raptors, waders, swans and ducks with wings spread, and upright flightless birds."""
    builder = SkeletonBuilder()
    flightless = rng.random() < 0.2
    length = rng.uniform(0.4, 0.8)  # tail base to breast
    girth = length * rng.uniform(0.28, 0.4)
    tilt = np.radians(rng.uniform(45, 75) if flightless else rng.uniform(5, 40))  # breast raised
    ahead = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    body_frame = frame(ahead, UP)
    shin = length * rng.uniform(0.2, 0.9 if flightless else 0.6)
    tarsus = shin * rng.uniform(0.6, 1.3)
    span = length * (rng.uniform(0.4, 0.7) if flightless else rng.uniform(0.8, 2.2))  # one wing
    sheet = 0.02 * max(2 * span, length + shin + tarsus)  # vanes stay a few voxels thick

    knee_drop = np.array([0.05, -0.35, 0.25]) * girth
    ankle_drop = shin * np.array([0.0, -np.cos(0.5), -np.sin(0.5)])
    pelvis = np.array([0.0, 0.3 * girth - knee_drop[1] - ankle_drop[1] + tarsus + 0.1 * girth, 0.0])
    spine = torso(
        builder, along([pelvis, pelvis + ahead * 0.5 * length], int(rng.integers(2, 4))), [girth] * 3
    )
    root, breast = spine[0], pelvis + ahead * 0.5 * length
    shapes: list[Shape] = [
        Ellipsoid(
            root,
            pelvis - ahead * 0.1 * length,
            np.array([0.45 * length, 0.85 * girth, 0.85 * girth]),
            body_frame,
        ),
        Ellipsoid(spine[-1], breast, np.array([0.35 * length, girth, girth]), body_frame),
    ]

    elevation = np.radians(rng.uniform(30, 85))
    neck_length = length * rng.uniform(0.15, 0.9)
    neck_path = arc(
        breast + ahead * 0.2 * length,
        [0.0, np.sin(elevation), np.cos(elevation)],
        neck_length,
        [rng.uniform(0.0, 1.2), 0.0, 0.0],
    )
    neck, neck_shapes = chain(
        builder, "neck", spine[-1], neck_path, int(rng.integers(2, 6)), 0.4 * girth, 0.28 * girth
    )
    size = girth * rng.uniform(0.45, 0.7)
    skull, head_shapes = head(
        builder,
        neck[-1],
        neck_path[-1],
        [0.0, -rng.uniform(0.0, 0.3), 1.0],
        size,
        size * rng.uniform(0.4, 2.5),
        rng.uniform(0.1, 0.3),
        jaw=rng.random() < 0.5,
    )
    shapes += neck_shapes + head_shapes
    if rng.random() < 0.25:  # a crest
        crown = neck_path[-1] + UP * 0.4 * size
        shapes.append(vane(skull, crown, crown + (UP - FORWARD) * 0.8 * size, 0.25 * size, UP, 0.5 * sheet))

    # Wings: shoulder, elbow, wrist (and hand) joints along the arm, feathers trailing behind.
    if flightless:
        arm = np.array([[0.25, -1.0, -0.2], [0.2, -1.0, 0.1], [0.1, -1.0, -0.1]])
    else:
        arm = np.array(
            [
                [1.0, rng.uniform(-0.2, 0.6), -0.4],
                [1.0, rng.uniform(-0.2, 0.3), 0.1],
                [1.0, -rng.uniform(0, 0.4), -0.3],
            ]
        )
    bones = span * np.array([0.3, 0.35, 0.35])[:, None] * (arm / np.linalg.norm(arm, axis=1, keepdims=True))
    wing = breast + np.array([0.6, 0.3, 0.0]) * girth + np.vstack([[0.0, 0.0, 0.0], np.cumsum(bones, axis=0)])
    count = int(rng.integers(3, 5))
    if count == 4:  # the hand splits into wrist and fingers
        wing = np.vstack([wing[:3], (wing[2] + wing[3]) / 2, wing[3:]])
    widths = span * rng.uniform(0.14, 0.22) * np.linspace(1.0, 0.6, count)
    for side, sign in SIDES:
        names = [f"{side}_{part}" for part in ("shoulder", "elbow", "wrist", "hand")[:count]]
        radii = np.maximum(girth * np.linspace(0.18, 0.05, count + 1), sheet)
        shapes += fin(builder, names, spine[-1], mirror(wing, sign), radii, widths, -FORWARD, sheet)[1]

    # Legs: thigh and shin hidden in the body, the foot (tarsus) bare down to the toes.
    toes = rng.random() < 0.6
    webbed = rng.random() < 0.3
    toe_length = tarsus * rng.uniform(0.3, 0.6)
    leg_radius = girth * rng.uniform(0.08, 0.15)
    for side, sign in SIDES:
        hip = pelvis + np.array([0.45, -0.3, 0.0]) * girth
        knee = hip + knee_drop
        ankle = knee + ankle_drop
        ball = np.array([ankle[0], 0.5 * leg_radius, ankle[2] + 0.1 * tarsus])
        points = mirror(
            [hip, knee, ankle, ball] + ([ball + FORWARD * 0.1 * toe_length] if toes else []), sign
        )
        names = [f"{side}_{part}" for part in ("thigh", "shin", "foot", "toes")[: len(points) - 1]]
        radii = np.array([2.0, 1.6, 1.0, 0.8, 0.7])[: len(points)] * leg_radius
        joints, leg_shapes = limb(builder, names, root, points, radii)
        shapes += leg_shapes
        for spread in (-0.5, 0.0, 0.5, np.pi):  # three toes forward, one back
            direction = mirror([np.sin(spread), 0.0, np.cos(spread)], sign)
            shapes.append(cone(joints[-1], points[-1], direction, toe_length, 0.7 * leg_radius))
        if webbed:
            shapes.append(
                vane(
                    joints[-1],
                    points[-1],
                    points[-1] + FORWARD * toe_length,
                    0.4 * toe_length,
                    RIGHT,
                    sheet,
                    0.0,
                )
            )

    tail_length = length * rng.uniform(0.3, 1.2)
    tail_points = along(
        [
            pelvis - ahead * 0.35 * length,
            pelvis - ahead * (0.35 * length + tail_length) + UP * rng.uniform(-0.3, 0.3) * tail_length,
        ],
        int(rng.integers(2, 5)),
    )
    count = len(tail_points) - 1
    widths = tail_length * rng.uniform(0.15, 0.35) * np.linspace(0.6, 1.0, count)
    radii = np.maximum(girth * np.linspace(0.3, 0.08, count + 1), sheet)
    shapes += fin(
        builder, [f"tail{i + 1}" for i in range(count)], root, tail_points, radii, widths, RIGHT, sheet, 0.0
    )[1]
    tags = ["animal", "flightless"] if flightless else ["animal"]
    return Draft(builder.skeleton(), builder.capsules() + shapes, "bird", blend=0.2 * girth, tags=tags)


def sample_aquatic(rng: np.random.Generator) -> Draft:
    """Fish, whales and dolphins, or octopuses, squid and jellyfish."""
    kind = rng.choice(["fish", "whale", "octopus", "squid", "jellyfish"], p=[0.5, 0.15, 0.15, 0.1, 0.1])
    if kind in ("fish", "whale"):
        return swimmer(rng, whale=kind == "whale")
    return cephalopod(rng, str(kind))


def swimmer(rng: np.random.Generator, whale: bool) -> Draft:
    """A streamlined body on a spine chain from the body centre to the tail, with fins or flippers."""
    builder = SkeletonBuilder()
    length = rng.uniform(0.6, 1.2)
    depth = length * (rng.uniform(0.1, 0.16) if whale else rng.uniform(0.1, 0.3))  # half the body's height
    flat = rng.uniform(0.8, 1.0) if whale else rng.uniform(0.35, 0.7)  # width over height
    sheet = 0.02 * length  # fins stay a few voxels thick
    centre = np.array([0.0, 1.5 * depth, 0.0])

    def radius(z: np.ndarray) -> np.ndarray:  # the body's profile, thickest a third of the way back
        t = np.clip(0.5 - z / length, 0.0, 1.0) ** 0.6
        return depth * (0.1 + 0.9 * np.sin(np.pi * t))

    root = builder.add("body", None, centre + FORWARD * 0.15 * length, depth)
    tail_base = centre - FORWARD * 0.5 * length
    count = int(rng.integers(3, 9))
    points = along([centre, tail_base], count + 1)
    spine, _ = limb(
        builder, [f"spine{i + 1}" for i in range(count)], root, points, 0.3 * radius(points[:, 2])
    )
    # Cross-sections flattened sideways: one segment per spine joint, overlapping its neighbours.
    shapes: list[Shape] = [
        FlatEllipsoid(
            root, centre + FORWARD * 0.2 * length, np.array([flat * depth, depth, 0.25 * length]), np.eye(3)
        )
    ]
    for joint, a, b in zip(spine, points[:-1], points[1:]):
        r = float(radius((a[2] + b[2]) / 2))
        half = max(0.65 * np.linalg.norm(b - a), 0.8 * r)
        shapes.append(FlatEllipsoid(joint, (a + b) / 2, np.array([flat * r, r, half]), np.eye(3)))
    size = float(radius(0.3 * length))
    _, head_shapes = head(
        builder,
        root,
        centre + FORWARD * 0.3 * length,
        FORWARD,
        size,
        size * rng.uniform(0.2, 1.2),
        0.6,
        jaw=rng.random() < 0.6,
    )
    shapes += head_shapes

    fin_length = length * rng.uniform(0.15, 0.3)
    tail_count = int(rng.integers(1, 3))
    if whale:  # horizontal flukes
        lobes = [(f"{side}_fluke", mirror([1.0, 0.0, -0.7], sign), -FORWARD, 0.3) for side, sign in SIDES]
    elif rng.random() < 0.5:  # a forked tail
        lobes = [
            (f"tail_{lobe}", np.array([0.0, y, -1.0]), -FORWARD, 0.3)
            for lobe, y in (("upper", 0.8), ("lower", -0.8))
        ]
    else:
        lobes = [("tail_fin", -FORWARD, UP, 0.0)]
    for name, direction, toward, shift in lobes:
        start = tail_base + unit(direction) * 0.2 * depth  # paired lobes get joints of their own
        tip = start + unit(direction) * fin_length
        shapes += fin(
            builder,
            [f"{name}{i + 1}" for i in range(tail_count)],
            spine[-1],
            along([start, tip], tail_count + 1),
            np.full(tail_count + 1, 0.1 * depth),
            np.full(tail_count, fin_length * rng.uniform(0.3, 0.6)),
            toward,
            sheet,
            shift,
        )[1]

    fins = [
        (
            "pectoral" if not whale else "flipper",
            root,
            centre + [0.5 * flat * depth, -0.4 * depth, 0.1 * length],
            [1.0, -0.6, -0.7],
        )
    ]
    if not whale and rng.random() < 0.5:
        fins.append(
            (
                "pelvic",
                spine[len(spine) // 3],
                centre + [0.4 * flat * depth, -0.7 * depth, -0.1 * length],
                [0.5, -1.0, -1.0],
            )
        )
    for name, parent, base, direction in fins:
        count = int(rng.integers(1, 3))
        reach = fin_length * rng.uniform(0.5, 1.0)
        for side, sign in SIDES:
            points = along(mirror([base, base + unit(direction) * reach], sign), count + 1)
            names = [f"{side}_{name}{i + 1}" for i in range(count)]
            shapes += fin(
                builder,
                names,
                parent,
                points,
                np.full(count + 1, 0.1 * depth),
                np.full(count, 0.35 * reach),
                -FORWARD,
                sheet,
            )[1]
    if rng.random() < (0.6 if whale else 0.9):  # the dorsal fin
        parent = spine[len(spine) // 4]
        base = builder.positions[parent] + UP * 0.6 * radius(builder.positions[parent][2])
        count = int(rng.integers(1, 3))
        reach = depth * rng.uniform(0.5, 1.5)
        points = along([base, base + unit([0.0, 1.0, -rng.uniform(0.2, 1.0)]) * reach], count + 1)
        widths = np.full(count, reach * rng.uniform(0.4, 0.9))
        shapes += fin(
            builder,
            [f"dorsal{i + 1}" for i in range(count)],
            parent,
            points,
            np.full(count + 1, 0.1 * depth),
            widths,
            -FORWARD,
            sheet,
            0.3,
        )[1]
    tags = ["animal", "marine mammal"] if whale else ["animal", "fish"]
    return Draft(builder.skeleton(), builder.capsules() + shapes, "aquatic", blend=0.3 * depth, tags=tags)


def cephalopod(rng: np.random.Generator, kind: str) -> Draft:
    """A body with 4-8 tapering tentacles radiating from beneath it (ahead of it for a squid)."""
    builder = SkeletonBuilder()
    size = rng.uniform(0.15, 0.3)
    arms = 8 if kind == "octopus" and rng.random() < 0.6 else int(rng.integers(4, 9))
    reach = size * rng.uniform(2.0, 5.0)
    thin = (size + reach) / 40  # tentacle tips stay a couple of voxels thick
    squid = kind == "squid"
    centre = np.array([0.0, 2 * size if squid else reach + size, 0.0])
    root = builder.add("body", None, centre, size)
    down = FORWARD if squid else -UP  # the way the tentacles reach
    if kind == "jellyfish":  # a bell with tentacles hanging from its rim
        shapes: list[Shape] = [Ellipsoid(root, centre, size * np.array([1.2, 0.6, 1.2]), np.eye(3))]
        rim = 0.9
    elif kind == "octopus":  # a head with the mantle sac above and behind it
        mantle = builder.add("mantle", root, centre + size * np.array([0.0, 0.5, -0.3]), 0.8 * size)
        shapes = [
            Ellipsoid(root, centre, size * np.array([1.0, 0.8, 1.0]), np.eye(3)),
            Ellipsoid(
                mantle,
                centre + size * np.array([0.0, 1.2, -0.7]),
                size * np.array([1.1, 1.3, 1.2]),
                frame([0, 1, -0.5], FORWARD),
            ),
        ]
        rim = 0.5
    else:  # squid: the mantle swept back with fins at its end
        mantle = builder.add("mantle", root, centre - FORWARD * 0.8 * size, 0.8 * size)
        end = centre - FORWARD * size * rng.uniform(3.0, 5.0)
        shapes = [
            Ellipsoid(root, centre, size * np.array([0.9, 0.9, 1.0]), np.eye(3)),
            Capsule(mantle, centre - FORWARD * 0.8 * size, end, 0.9 * size, 0.3 * size),
        ]
        shapes += [
            vane(mantle, end + FORWARD * size, end, size, mirror(RIGHT, sign), thin) for _, sign in SIDES
        ]
        rim = 0.5
    count = int(rng.integers(3, 9))
    twist = rng.uniform(-0.8, 0.8)
    for k in range(arms):
        angle = 2 * np.pi * (k + rng.uniform(-0.2, 0.2)) / arms
        out = (
            np.array([np.sin(angle), np.cos(angle), 0.0])
            if squid
            else np.array([np.sin(angle), 0.0, np.cos(angle)])
        )
        dip = np.radians(rng.uniform(60, 85) if kind == "jellyfish" else rng.uniform(20, 60))
        curl = rng.uniform(-0.5, 0.5) if kind == "jellyfish" else rng.uniform(0.5, 3.0)  # tips curl back up
        path = arc(
            centre + (rim * out + 0.5 * down) * size,
            out * np.cos(dip) + down * np.sin(dip),
            reach * rng.uniform(0.7, 1.0),
            np.cross(out, -down) * curl + down * twist,
        )
        base = max((0.12 if kind == "jellyfish" else 0.25) * size, 2 * thin)
        shapes += chain(builder, f"tentacle{k + 1}_", root, path, count, base, thin)[1]
    return Draft(
        builder.skeleton(), builder.capsules() + shapes, "aquatic", blend=0.15 * size, tags=["animal", kind]
    )


def sample_serpent(rng: np.random.Generator) -> Draft:
    """Snakes (in an S or coiled), eels and worms: one long tapering chain from the tail to the head."""
    builder = SkeletonBuilder()
    kind = str(rng.choice(["snake", "eel", "worm"], p=[0.6, 0.2, 0.2]))
    radius = rng.uniform(0.05, 0.09) if kind == "worm" else rng.uniform(0.015, 0.035)  # of a ~1 m body
    t = np.linspace(0.0, 1.0, 200)
    count = int(rng.integers(8, 31))
    if kind == "snake" and count >= 20 and rng.random() < 0.5:  # coiled from the tail outwards
        turns = rng.uniform(1.2, count / 10)
        angle = turns * 2 * np.pi * t
        ring = radius * (rng.uniform(3.0, 5.0) + rng.uniform(2.3, 3.0) * angle / (2 * np.pi))
        path = np.stack([ring * np.cos(angle), np.full_like(t, radius), ring * np.sin(angle)], axis=1)
    else:  # an S-curve along the ground
        waves, phase = rng.uniform(0.5, count / 10), rng.uniform(0, 2 * np.pi)  # 10+ joints a wave
        sway = rng.uniform(0.05, 0.2) * np.sin(2 * np.pi * waves * t + phase)
        path = np.stack([sway, np.full_like(t, radius), t], axis=1)
    if kind == "snake" and rng.random() < 0.3:  # the head raised to strike
        path[:, 1] += rng.uniform(0.1, 0.25) * np.clip((t - 0.8) / 0.2, 0.0, 1.0) ** 2

    points = along(path, count + 1)  # the tail tip, the joints, and the head
    s = np.linspace(0.0, 1.0, count + 1)
    if kind == "worm":
        radii = radius * (0.6 + 0.4 * np.sin(np.pi * s))
    else:
        radii = (
            radius
            * np.clip(0.15 + 0.85 * s / 0.35, None, 1.0)
            * (1.0 - 0.2 * np.clip((s - 0.85) / 0.15, 0.0, 1.0))
        )
    middle = count // 2
    root = builder.add("body", None, points[middle], radii[middle])
    spine, front = limb(
        builder,
        [f"spine{i + 1}" for i in range(count - middle - 1)],
        root,
        points[middle + 1 :],
        radii[middle + 1 :],
    )
    tail, back = limb(
        builder,
        [f"tail{i + 1}" for i in range(middle - 1)],
        root,
        points[middle - 1 :: -1],
        radii[middle - 1 :: -1],
    )
    size = radii[-1] * (1.1 if kind == "worm" else rng.uniform(1.3, 1.8))
    forward = unit(points[-1] - points[-2]) * [1.0, 0.0, 1.0]
    skull, head_shapes = head(
        builder,
        spine[-1],
        points[-1],
        forward,
        size,
        size * (0.2 if kind == "worm" else rng.uniform(0.3, 0.8)),
        1.0 if kind == "worm" else 0.6,
        jaw=kind != "worm" and rng.random() < 0.6,
    )
    shapes = front + back + head_shapes
    body = tail[::-1] + [root] + spine  # the joints at points[1:-1], tail to head
    if kind == "worm":  # ring segments
        shapes += [
            Ellipsoid(
                joint,
                points[i],
                radii[i] * np.array([0.35, 1.15, 1.15]),
                frame(points[i + 1] - points[i - 1], UP),
            )
            for i, joint in enumerate(body, start=1)
        ]
    elif kind == "eel":  # a fin ridge along the back
        sheet = max(0.4 * radius, 0.012 * np.ptp(path, axis=0).max())
        shapes += [
            vane(joint, points[i], points[i + 1], radii[i], UP, sheet, 0.8)
            for i, joint in enumerate(body, start=1)
        ]
    elif rng.random() < 0.3:
        shapes += spikes(builder, body, 0.6)
    return Draft(
        builder.skeleton(), builder.capsules() + shapes, "serpent", blend=0.5 * radius, tags=["animal", kind]
    )


def sample_arthropod(rng: np.random.Generator) -> Draft:
    """Insects, spiders, and clawed scorpions, crabs and lobsters."""
    kind = str(
        rng.choice(["insect", "spider", "scorpion", "crab", "lobster"], p=[0.35, 0.3, 0.12, 0.13, 0.1])
    )
    builder = SkeletonBuilder()
    size = rng.uniform(0.1, 0.18)  # radius of the body segment the legs grow from
    legs = 6 if kind == "insect" else 8
    leg_length = size * (rng.uniform(3.0, 8.0) if kind == "spider" else rng.uniform(2.5, 5.0))
    thin = (size + leg_length) / 50  # legs and antennae stay a couple of voxels thick
    height = size * rng.uniform(0.8, 1.6)
    centre = np.array([0.0, height, 0.0])
    tags = ["animal", kind]
    root = builder.add(
        {"insect": "thorax", "spider": "cephalothorax"}.get(kind, "carapace"), None, centre, size
    )
    body = {"crab": [1.5, 0.55, 1.0], "insect": [0.9, 0.8, 1.2], "spider": [1.0, 0.7, 1.1]}.get(
        kind, [0.9, 0.5, 1.2]
    )
    shapes: list[Shape] = [Ellipsoid(root, centre, size * np.array(body), np.eye(3))]

    # Legs in pairs from front to back, each sprawling out, up to a knee and down to the ground.
    yaws = np.radians(np.linspace(30, 150, legs // 2) if kind != "crab" else np.linspace(60, 140, legs // 2))
    lift = np.radians(rng.uniform(20, 60))
    for k, yaw in enumerate(yaws + np.radians(rng.uniform(-8, 8, len(yaws)))):
        lengths = leg_length * (1.0 + rng.uniform(-0.15, 0.15)) * np.array([0.08, 0.35, 0.37, 0.2])
        out = np.array([np.sin(yaw), 0.0, np.cos(yaw)])
        hip = centre + out * 0.6 * size * np.array(body) - UP * 0.2 * size
        points = jointed_leg(hip, out, lengths, lift, thin)
        radii = np.linspace(max(0.2 * size, 2 * thin), thin, 5)
        for side, sign in SIDES:
            names = [f"leg{k + 1}_{side}_{part}" for part in ("coxa", "femur", "tibia", "tarsus")]
            shapes += limb(builder, names, root, mirror(points, sign), radii)[1]

    front = centre + FORWARD * body[2] * size
    if kind in ("insect", "spider"):
        count = 1 if kind == "spider" else int(rng.integers(1, 5))
        length = size * (rng.uniform(1.5, 3.0) if kind == "spider" else rng.uniform(1.5, 5.0))
        bulk = size * (rng.uniform(0.8, 1.4) if kind == "spider" else rng.uniform(0.5, 1.2))
        waist = centre - FORWARD * 0.9 * body[2] * size
        points = along(
            arc(waist, [0.0, rng.uniform(-0.2, 0.4), -1.0], length, [rng.uniform(-0.5, 0.3), 0.0, 0.0]),
            count + 1,
        )
        names = ["abdomen"] if kind == "spider" else [f"abdomen{i + 1}" for i in range(count)]
        joints, _ = limb(
            builder, names, root, points, np.full(count + 1, 0.5 * size)
        )  # segments are ellipsoids
        for i, (joint, a, b) in enumerate(zip(joints, points[:-1], points[1:])):
            swell = bulk * np.sin(np.pi * (i + 0.5) / count) ** 0.5
            shapes.append(
                Ellipsoid(
                    joint,
                    (a + b) / 2,
                    np.array([0.55 * np.linalg.norm(b - a) + 0.2 * swell, 0.85 * swell, swell]),
                    frame(b - a, UP),
                )
            )
        skull = (
            builder.add("head", root, front - FORWARD * 0.2 * size, 0.5 * size) if kind == "insect" else root
        )
        if kind == "insect":
            face = front + FORWARD * 0.5 * size
            shapes.append(Ellipsoid(skull, face, size * rng.uniform(0.5, 0.8) * np.ones(3), np.eye(3)))
            antenna, bend, count = (
                size * rng.uniform(1.5, 5.0),
                [rng.uniform(-1.0, 0.5), 0.0, 0.0],
                int(rng.integers(2, 5)),
            )
            for side, sign in SIDES:
                base = face + mirror([0.25, 0.4, 0.3], sign) * size
                path = arc(base, mirror([0.4, 0.8, 0.8], sign), antenna, bend)
                shapes += chain(builder, f"{side}_antenna", skull, path, count, 1.5 * thin, thin)[1]
            if rng.random() < 0.6:  # wings: one or two pairs
                tags.append("winged")
                for pair in range(int(rng.integers(1, 3))):
                    span, count = leg_length * rng.uniform(0.6, 1.1), int(rng.integers(1, 3))
                    for side, sign in SIDES:
                        base = centre + np.array([0.3, 0.7, 0.3 - 0.6 * pair]) * size
                        points = along(
                            mirror([base, base + unit([1.0, 0.2, -0.5 - 0.3 * pair]) * span], sign), count + 1
                        )
                        names = [f"{side}_wing{pair + 1}_{i + 1}" for i in range(count)]
                        shapes += fin(
                            builder,
                            names,
                            root,
                            points,
                            np.full(count + 1, thin),
                            np.full(count, 0.3 * span),
                            -FORWARD,
                            thin,
                            0.3,
                        )[1]
            elif rng.random() < 0.5:  # beetle wing cases, carried by the thorax
                tags.append("shell")
                shapes.append(
                    Ellipsoid(
                        root,
                        (centre + points[-1]) / 2 + UP * 0.3 * bulk,
                        np.array([1.1 * bulk, 0.8 * bulk, 0.5 * length + size]),
                        np.eye(3),
                    )
                )
        jaws = "mandible" if kind == "insect" else "fang"
        if rng.random() < 0.6:
            mouth = (face + FORWARD * 0.4 * size) if kind == "insect" else front - UP * 0.3 * size
            for side, sign in SIDES:
                tip = mouth + mirror([0.3, -0.5, 0.6], sign) * size
                shapes += limb(
                    builder,
                    [f"{side}_{jaws}"],
                    skull,
                    np.array([mouth + mirror([0.2 * size, 0, 0], sign), tip]),
                    np.array([0.2, 0.08]) * size,
                )[1]
    else:  # claws ahead, and a tail behind: curled over the back with a sting, or straight with a fan
        reach = size * rng.uniform(1.5, 3.0)
        for side, sign in SIDES:
            arm = np.array(
                [[0.0, 0.0, 0.0], [0.6, 0.1, 0.3], [0.7, 0.15, 0.9], [0.7, 0.15, 1.2], [0.7, 0.15, 1.6]]
            )
            points = mirror(front - FORWARD * 0.3 * size + RIGHT * 0.4 * size + arm * reach, sign)
            names = [f"{side}_claw_{part}" for part in ("shoulder", "elbow", "wrist", "hand")]
            joints, arm_shapes = limb(
                builder, names, root, points, np.array([0.12, 0.12, 0.15, 0.2, 0.08]) * reach
            )
            finger = builder.add(
                f"{side}_claw_finger",
                joints[-1],
                points[-2] + mirror([-0.1, 0.0, 0.0], sign) * reach,
                0.1 * reach,
            )
            shapes += arm_shapes + [
                Ellipsoid(
                    joints[-1], (points[-2] + points[-3]) / 2, reach * np.array([0.15, 0.1, 0.3]), np.eye(3)
                ),
                cone(
                    finger,
                    builder.positions[finger],
                    mirror([-0.3, 0.0, 1.0], sign),
                    0.45 * reach,
                    0.08 * reach,
                ),
            ]
        if kind != "crab":
            count = int(rng.integers(4, 8))
            curl = rng.uniform(2.5, 3.5) if kind == "scorpion" else rng.uniform(-0.3, 0.3)
            length = size * rng.uniform(3.0, 6.0)
            path = arc(
                centre - FORWARD * size, -FORWARD + 0.3 * UP * (kind == "scorpion"), length, [curl, 0.0, 0.0]
            )
            tail, tail_shapes = chain(builder, "tail", root, path, count, 0.5 * size, 0.25 * size)
            shapes += tail_shapes
            if kind == "scorpion":
                shapes += [
                    Ellipsoid(tail[-1], path[-1], 0.3 * size * np.ones(3), np.eye(3)),
                    cone(tail[-1], path[-1], path[-1] - path[-3] - UP * 0.01, 0.5 * size, 0.12 * size),
                ]
            else:
                fan = path[-1] - FORWARD * 0.6 * size
                shapes += [
                    vane(
                        tail[-1], path[-1], fan + mirror([0.5 * size, 0, 0], s), 0.35 * size, RIGHT, thin, 0.0
                    )
                    for _, s in SIDES
                ]
    return Draft(builder.skeleton(), builder.capsules() + shapes, "arthropod", blend=0.2 * size, tags=tags)


def jointed_leg(
    hip: np.ndarray, out: np.ndarray, lengths: np.ndarray, lift: float, foot: float
) -> np.ndarray:
    """Coxa, femur, tibia and tarsus points and the foot of a leg sprawling from `hip` along the
    level direction `out`: the femur rises by `lift` to a knee, the tibia falls towards the ground."""
    coxa = hip + out * lengths[0]
    knee = coxa + lengths[1] * (out * np.cos(lift) + UP * np.sin(lift))
    fall = np.clip((knee[1] - 0.5 * lengths[3]) / lengths[2], 0.2, 1.0)
    ankle = knee + lengths[2] * (out * np.sqrt(1.0 - fall**2) - UP * fall)
    tip = ankle + out * 0.6 * lengths[3]
    tip[1] = foot
    return np.array([hip, coxa, knee, ankle, tip])
