"""Plants and articulated objects as drafts: chains that branch, and rigid parts on hinges.

Plants grow as bending chains from a root at their base (trees, flowers, cacti, tufts of grass or
seaweed), their foliage, petals and leaves owned by the joints they hang from. Objects are rigid
parts, boxes and discs, each owned by the joint at its pivot, as artists rig props: a lamp's arm
segments, a chest's lid, a car's wheels, a flail's chain.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rigcli.data.synth.body import Box, Capsule, Disc, Ellipsoid, Shape
from rigcli.data.synth.draft import Draft, SkeletonBuilder
from rigcli.geometry import unit

UP = np.array([0.0, 1.0, 0.0])
ACROSS = np.array([1.0, 0.0, 0.0])  # the model's left; things that open toward +Z hinge about it
FORWARD = np.array([0.0, 0.0, 1.0])

# Mechanisms' blend as a share of their thinnest part: crisp seams and weights close to one joint
# per vertex, as artists skin rigid parts.
RIGID = 0.05

Generators = dict[str, tuple[Callable[[np.random.Generator], Draft], float]]


def frame(first: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """A rotation whose columns are `first`, the part of `hint` across it, and their cross product."""
    first = unit(first)
    across = hint - (hint @ first) * first
    if np.linalg.norm(across) < 1e-6:  # hint along first: any perpendicular will do
        across = np.cross(first, ACROSS if abs(first[0]) < 0.9 else UP)
    across = unit(across)
    return np.stack([first, across, np.cross(first, across)], axis=1)


def splay(direction: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """`direction` turned by `angle` radians toward a random perpendicular."""
    side = frame(direction, rng.normal(size=3))[:, 1]
    return np.cos(angle) * unit(direction) + np.sin(angle) * side


def curve(
    start: np.ndarray,
    direction: np.ndarray,
    length: float,
    count: int,
    bend: float,
    lift: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """`(count,3)` points `length / count` apart after `start`, setting off along `direction`.

    At every step the heading wanders by about `bend` radians and leans up by `lift` (down where
    negative): branches reaching for light, a rope sagging.
    """
    heading, point, points = unit(direction), np.asarray(start, np.float64), []
    for _ in range(count):
        heading = unit(heading + bend * rng.normal(size=3) + lift * UP)
        point = point + length / count * heading
        points.append(point)
    return np.array(points)


def branch(
    builder: SkeletonBuilder,
    name: str,
    parent: int,
    direction: np.ndarray,
    length: float,
    count: int,
    radii: np.ndarray | float,
    rng: np.random.Generator,
    bend: float = 0.15,
    lift: float = 0.0,
) -> list[int]:
    """A chain of `count` joints growing out of `parent` along a `curve`, with body `radii`."""
    points = curve(builder.positions[parent], direction, length, count, bend, lift, rng)
    return builder.chain(name, parent, points, radii)


def bar(joint: int, start: np.ndarray, end: np.ndarray, axis: np.ndarray, width: float, depth: float) -> Box:
    """A box from `start` to `end`, `width` along `axis` and `depth` across it; it overruns both
    ends by half its depth, so it encloses the pivots it spans."""
    half = np.array([np.linalg.norm(end - start) + depth, width, depth]) / 2
    return Box(joint, (start + end) / 2, half, frame(end - start, axis), rounding=0.3 * half[1:].min())


def hinge(
    builder: SkeletonBuilder,
    shapes: list[Shape],
    name: str,
    parent: int,
    pivot: np.ndarray,
    end: np.ndarray,
    axis: np.ndarray,
    width: float,
    depth: float,
    tip: bool = False,
) -> int:
    """A joint at `pivot` turning about `axis`: a lid, door, blade or arm segment.

    It owns a `bar` from the pivot to `end` and a knuckle, a disc around the pivot, so the joint
    sits inside its part and the part looks hinged. With `tip`, its bone ends at the far edge
    (joint `NAME_end`), as artists rig lids and doors.
    """
    joint = builder.add(name, parent, pivot, depth / 2)
    radius, half_thickness = 0.6 * depth, 0.55 * width
    shapes.append(bar(joint, pivot, end, axis, width, depth))
    shapes.append(Disc(joint, pivot, unit(axis), radius, half_thickness, 0.4 * min(radius, half_thickness)))
    if tip:
        builder.add(f"{name}_end", joint, end, depth / 2)
    return joint


def linkage(
    builder: SkeletonBuilder,
    shapes: list[Shape],
    names: list[str],
    parent: int,
    points: np.ndarray,
    axis: np.ndarray,
    width: float,
    depth: float,
) -> list[int]:
    """A `hinge` per name at `points[:-1]`, each the child of the last, its bar reaching the next point."""
    joints = []
    for name, pivot, end in zip(names, points[:-1], points[1:]):
        parent = hinge(builder, shapes, name, parent, pivot, end, axis, width, depth)
        joints.append(parent)
    return joints


def stand(builder: SkeletonBuilder, shapes: list[Shape], radius: float, half: float, bevel: float) -> int:
    """The root joint, `base`: a disc of `radius`, `half` half-thick, lying on the floor, that it owns."""
    root = builder.add("base", None, UP * half, radius)
    shapes.append(Disc(root, UP * half, UP, radius, half, bevel))
    return root


def zigzag(start: np.ndarray, tilts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """`start` and the ends of segments of `lengths`, each tilted `tilts` radians from vertical
    toward +Z: the pivots of an arm reaching forward."""
    steps = lengths[:, None] * np.stack([np.zeros_like(tilts), np.cos(tilts), np.sin(tilts)], axis=1)
    return start + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def leaf(joint: int, base: np.ndarray, direction: np.ndarray, normal: np.ndarray, size: np.ndarray) -> Ellipsoid:
    """A flat ellipsoid from `base` along `direction`, `size` = (length, width, thickness), facing `normal`."""
    rotation = frame(direction, np.cross(normal, direction))
    return Ellipsoid(joint, base + unit(direction) * size[0] / 2, np.array([size[0] / 2, size[1], size[2]]), rotation)


def choose(generators: Generators, rng: np.random.Generator) -> Draft:
    """Draft from one of `generators`, picked in proportion to its share."""
    makers, shares = zip(*generators.values())
    return makers[rng.choice(len(makers), p=np.array(shares) / sum(shares))](rng)


# --- plants -------------------------------------------------------------------------------------


def sample_plant(rng: np.random.Generator) -> Draft:
    """A tree, flower, cactus or tuft of grass or seaweed, rooted at its base."""
    return choose(PLANTS, rng)


def sample_tree(rng: np.random.Generator) -> Draft:
    """A trunk that branches two or three levels deep, with foliage at the end of every chain."""
    height = rng.uniform(2.0, 10.0)
    thinnest = height / 60  # about two voxels: thinner twigs would break up when meshed
    radius = height * rng.uniform(0.03, 0.06)
    builder = SkeletonBuilder()
    root = builder.add("root", None, np.zeros(3), radius)
    count = int(rng.integers(3, 7))
    trunk = branch(builder, "trunk", root, UP, height * rng.uniform(0.45, 0.7), count,
                   radius * np.linspace(1.0, 0.6, count), rng, bend=0.08, lift=0.05)
    tips: list[int] = []
    grow(builder, "branch", trunk, int(rng.integers(2, 4)), 4, thinnest, rng, tips)

    shapes: list[Shape] = builder.capsules()
    flare = np.array([2.0, 0.8, 2.0]) * radius
    shapes.append(Ellipsoid(root, np.zeros(3), flare, np.eye(3)))
    if rng.random() < 0.8:  # the rest are bare, winter trees
        foliage = height * rng.uniform(0.08, 0.18)
        for tip in tips:
            radii = foliage * rng.uniform(0.7, 1.2) * np.array([1.0, rng.uniform(0.6, 0.9), 1.0])
            shapes.append(Ellipsoid(tip, builder.positions[tip], radii, frame(UP, rng.normal(size=3))))
    return Draft(builder.skeleton(), shapes, "plant", blend=radius * 0.5, tags=["tree"])


def grow(
    builder: SkeletonBuilder,
    name: str,
    chain: list[int],
    levels: int,
    sprouts: int,
    thinnest: float,
    rng: np.random.Generator,
    tips: list[int],
) -> None:
    """Sprout `sprouts // 2` to `sprouts` branches from the outer half of `chain`, and from theirs,
    `levels` deep.

    Every chain's last joint is appended to `tips`. Chains get shorter and have fewer joints each
    level (4, 3, 2 at most), which keeps the deepest trees under 80 joints.
    """
    tips.append(chain[-1])
    if levels == 0:
        return
    points = np.array([builder.positions[j] for j in chain])
    length = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
    direction = unit(points[-1] - points[0])
    for k in range(int(rng.integers(sprouts // 2, sprouts + 1))):
        attach = chain[int(rng.integers(len(chain) // 2, len(chain)))]
        radius = max(builder.radii[attach] * rng.uniform(0.55, 0.75), thinnest)
        count = int(rng.integers(2, 2 + levels))
        sprout = branch(builder, f"{name}{k + 1}_", attach, splay(direction, rng.uniform(0.5, 1.1), rng),
                        length * rng.uniform(0.5, 0.8), count,
                        np.maximum(radius * np.linspace(1.0, 0.6, count), thinnest), rng, bend=0.15, lift=0.06)
        grow(builder, f"{name}{k + 1}.", sprout, levels - 1, 2, thinnest, rng, tips)


def sample_flower(rng: np.random.Generator) -> Draft:
    """A stem with a few leaves and a head of petals, each petal and leaf a joint of its own."""
    height = rng.uniform(0.15, 0.8)
    thickness = height * rng.uniform(0.02, 0.025)  # of petals and leaves: two voxels a side
    radius = height * rng.uniform(0.018, 0.03)
    builder = SkeletonBuilder()
    root = builder.add("root", None, np.zeros(3), radius)
    count = int(rng.integers(3, 7))
    stem = branch(builder, "stem", root, UP, height, count, radius, rng, bend=0.12, lift=0.05)
    shapes: list[Shape] = builder.capsules()

    top = builder.positions[stem[-1]]
    facing = unit(top - builder.positions[stem[-2]] + FORWARD * rng.uniform(0.0, 1.0))
    head_radius = height * rng.uniform(0.06, 0.12)
    centre = top + facing * head_radius * 0.3
    head = builder.add("head", stem[-1], centre, head_radius)
    shapes.append(Disc(head, centre, facing, head_radius, head_radius * 0.35, head_radius * 0.3))
    petals = int(rng.integers(5, 13))
    cup = rng.uniform(0.0, 0.9)  # petals rise out of the head's plane: flat daisy to tulip
    petal_size = np.array([head_radius * rng.uniform(1.2, 2.5), head_radius * rng.uniform(0.3, 0.5), thickness])
    first = frame(facing, rng.normal(size=3))
    for i, angle in enumerate(2 * np.pi * (np.arange(petals) + rng.uniform(-0.15, 0.15, petals)) / petals):
        out = np.cos(angle) * first[:, 1] + np.sin(angle) * first[:, 2]
        base = centre + out * head_radius * 0.6
        petal = builder.add(f"petal{i + 1}", head, base, thickness)
        shapes.append(leaf(petal, base, np.cos(cup) * out + np.sin(cup) * facing, facing, petal_size))

    for i in range(int(rng.integers(0, 4))):
        node = stem[int(rng.integers(0, len(stem) - 1))]
        out = frame(UP, rng.normal(size=3))[:, 1]
        base = builder.positions[node] + out * radius * 0.5
        joint = builder.add(f"leaf{i + 1}", node, base, thickness)
        leaf_size = np.array([height * rng.uniform(0.15, 0.3), height * rng.uniform(0.03, 0.06), thickness])
        shapes.append(leaf(joint, base, out + UP * rng.uniform(0.1, 0.8), UP, leaf_size))
    return Draft(builder.skeleton(), shapes, "plant", blend=radius, tags=["flower"])


def sample_cactus(rng: np.random.Generator) -> Draft:
    """A thick trunk with arms that set off sideways and turn upward, sometimes in a pot."""
    height = rng.uniform(0.3, 3.0)
    radius = height * rng.uniform(0.09, 0.16)
    builder = SkeletonBuilder()
    root = builder.add("root", None, np.zeros(3), radius)
    count = int(rng.integers(5, 8))
    trunk = branch(builder, "trunk", root, UP, height, count, radius * np.linspace(1.0, 0.85, count),
                   rng, bend=0.05, lift=0.1)
    for k in range(int(rng.integers(0, 5))):
        attach = trunk[int(rng.integers(0, len(trunk) - 1))]
        outward = frame(UP, rng.normal(size=3))[:, 1] + UP * rng.uniform(0.0, 0.4)
        count = int(rng.integers(3, 5))
        arm_radius = builder.radii[attach] * rng.uniform(0.5, 0.75)
        branch(builder, f"arm{k + 1}_", attach, outward, height * rng.uniform(0.3, 0.55), count,
               arm_radius * np.linspace(1.0, 0.85, count), rng, bend=0.05, lift=0.45)
    shapes: list[Shape] = builder.capsules()
    if rng.random() < 0.4:
        pot = radius * rng.uniform(1.4, 2.0)
        shapes.append(Disc(root, UP * 0.3 * pot, UP, pot, pot * 0.8, pot * 0.2))
    return Draft(builder.skeleton(), shapes, "plant", blend=radius * 0.3, tags=["cactus"])


def sample_tuft(rng: np.random.Generator) -> Draft:
    """Blades of grass or fronds of seaweed, each a chain from one root, swaying or drooping."""
    height = rng.uniform(0.2, 2.0)
    radius = height * rng.uniform(0.025, 0.04)
    thinnest = height / 70
    builder = SkeletonBuilder()
    root = builder.add("root", None, np.zeros(3), radius)
    bend, lift = rng.uniform(0.05, 0.3), rng.uniform(-0.08, 0.04)
    for k in range(int(rng.integers(3, 10))):
        count = int(rng.integers(3, 9))
        branch(builder, f"blade{k + 1}_", root, splay(UP, rng.uniform(0.05, 0.7), rng),
               height * rng.uniform(0.6, 1.0), count, np.maximum(radius * np.linspace(1.0, 0.5, count), thinnest),
               rng, bend=bend, lift=lift)
    shapes: list[Shape] = builder.capsules()
    base = height * rng.uniform(0.05, 0.1)
    shapes.append(Ellipsoid(root, np.zeros(3), np.array([base, base * 0.5, base]), np.eye(3)))
    return Draft(builder.skeleton(), shapes, "plant", blend=radius, tags=["tuft"])


PLANTS: Generators = {
    "tree": (sample_tree, 0.4),
    "flower": (sample_flower, 0.25),
    "cactus": (sample_cactus, 0.15),
    "tuft": (sample_tuft, 0.2),
}


# --- mechanisms ---------------------------------------------------------------------------------


def sample_mechanism(rng: np.random.Generator) -> Draft:
    """A hinged object: lamp, robot arm, chain, chest, laptop or cabinet, scissors or pliers, car or
    cart, flail or nunchaku, or a boxy robot toy."""
    return choose(MECHANISMS, rng)


def sample_lamp(rng: np.random.Generator) -> Draft:
    """A desk lamp: a base, two or three arm segments zig-zagging up and forward, and a shade."""
    size = rng.uniform(0.4, 0.9)
    width, depth = size * rng.uniform(0.035, 0.06), size * rng.uniform(0.03, 0.05)
    base_radius, base_half = size * rng.uniform(0.12, 0.2), size * rng.uniform(0.02, 0.035)
    builder, shapes = SkeletonBuilder(), []
    root = stand(builder, shapes, base_radius, base_half, 0.5 * base_half)
    segments = int(rng.integers(2, 4))
    # Tilts from vertical toward +Z: up and a little back, then forward, then down toward the desk.
    tilts = np.array([rng.uniform(-0.5, 0.3), rng.uniform(0.7, 1.6), rng.uniform(1.3, 2.3)])[:segments]
    start = UP * (2 * base_half + 0.4 * depth)  # the first knuckle sinks into the base
    points = zigzag(start, tilts, size * rng.uniform(0.3, 0.5, segments))
    arm = linkage(builder, shapes, [f"arm{i + 1}" for i in range(segments)], root, points, ACROSS, width, depth)
    aim = rng.uniform(2.0, 3.0)
    shade = np.array([0.0, np.cos(aim), np.sin(aim)]) * size * rng.uniform(0.15, 0.3)
    head = hinge(builder, shapes, "head", arm[-1], points[-1], points[-1] + 0.4 * shade, ACROSS, width, depth)
    shapes.append(Capsule(head, points[-1], points[-1] + shade, width, size * rng.uniform(0.08, 0.14)))
    return Draft(builder.skeleton(), shapes, "mechanism", blend=RIGID * depth, tags=["object", "lamp"])


def sample_robot_arm(rng: np.random.Generator) -> Draft:
    """An industrial arm: base, turntable, shoulder, elbow and wrist, and a two-finger gripper."""
    reach = rng.uniform(0.5, 2.0)
    width, depth = reach * rng.uniform(0.07, 0.11), reach * rng.uniform(0.06, 0.09)
    base_radius, base_half = reach * rng.uniform(0.14, 0.22), reach * rng.uniform(0.025, 0.04)
    builder, shapes = SkeletonBuilder(), []
    root = stand(builder, shapes, base_radius, base_half, 0.4 * base_half)
    table = UP * (2 * base_half + base_half)
    turntable = builder.add("turntable", root, table, base_radius * 0.7)
    shapes.append(Disc(turntable, table, UP, base_radius * 0.7, base_half, 0.4 * base_half))
    shoulder = table + UP * reach * rng.uniform(0.1, 0.25)
    shapes.append(bar(turntable, table, shoulder, ACROSS, width * 1.2, depth * 1.2))
    tilts = np.array([rng.uniform(-0.4, 0.8), rng.uniform(0.9, 2.2), rng.uniform(1.2, 2.8)])
    lengths = reach * np.array([rng.uniform(0.35, 0.55), rng.uniform(0.3, 0.5), rng.uniform(0.06, 0.1)])
    points = zigzag(shoulder, tilts, lengths)
    elbow = linkage(builder, shapes, ["shoulder", "elbow"], turntable, points[:3], ACROSS, width, depth)[-1]
    # The wrist's bar is the palm: wide enough to carry a finger at each side.
    palm, finger_width = width * 1.3, width * 0.35
    wrist = hinge(builder, shapes, "wrist", elbow, points[2], points[3], ACROSS, palm, depth)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pivot = points[3] + sign * ACROSS * (palm - finger_width) / 2
        hinge(builder, shapes, f"finger_{side}", wrist, pivot, pivot + unit(points[3] - points[2]) * lengths[1] * 0.3,
              ACROSS, finger_width, depth * 0.5)
    return Draft(builder.skeleton(), shapes, "mechanism", blend=RIGID * depth, tags=["robot", "robot_arm"])


def links(builder: SkeletonBuilder, joints: list[int], radius: float, style: str) -> list[Shape]:
    """The links of a chain through `joints`, each owned by the joint it hangs from: a rope of
    capsules, beads on a cord, or oval links that turn a quarter from one to the next."""
    shapes: list[Shape] = []
    for i, (a, b) in enumerate(zip(joints[:-1], joints[1:])):
        start, end = builder.positions[a], builder.positions[b]
        if style == "links":
            flat = [1.8 * radius, radius] if i % 2 == 0 else [radius, 1.8 * radius]
            radii = np.array([0.65 * np.linalg.norm(end - start), *flat])
            shapes.append(Ellipsoid(a, (start + end) / 2, radii, frame(end - start, FORWARD)))
        else:
            shapes.append(Capsule(a, start, end, radius, radius))
        if style == "beads":
            shapes.append(Ellipsoid(b, end, np.full(3, 2.2 * radius), np.eye(3)))
    return shapes


def sample_chain(rng: np.random.Generator) -> Draft:
    """A rope, bead necklace or link chain of 5-30 links hanging from an anchor, with a pendant."""
    length = rng.uniform(0.3, 2.0)
    radius = length * rng.uniform(0.022, 0.035)
    style = ("rope", "beads", "links")[int(rng.integers(3))]
    builder = SkeletonBuilder()
    root = builder.add("anchor", None, np.zeros(3), radius)
    direction = splay(-UP, rng.uniform(0.0, 1.4), rng)
    chain = branch(builder, "link", root, direction, length, int(rng.integers(5, 31)), radius, rng,
                   bend=rng.uniform(0.05, 0.3), lift=-rng.uniform(0.0, 0.15))
    shapes = links(builder, [root, *chain], radius, style)
    shapes.append(Box(root, np.zeros(3), np.full(3, 2.0 * radius), np.eye(3), 0.5 * radius))
    end = builder.positions[chain[-1]]
    shapes.append(Ellipsoid(chain[-1], end - UP * 2 * radius, radius * np.array([2.5, 3.5, 1.5]), np.eye(3)))
    tag = "accessory" if style == "beads" else "object"
    return Draft(builder.skeleton(), shapes, "mechanism", blend=0.5 * radius, tags=[tag, "chain"])


def sample_hinged(rng: np.random.Generator) -> Draft:
    """A chest with a lid, a laptop with a screen, or a cabinet with one or two doors, each open
    by a random angle; the root is at the base and the body is its own joint, as in artists' props."""
    kind = ("chest", "laptop", "cabinet")[int(rng.integers(3))]
    width = rng.uniform(0.3, 1.2)
    depth, height, thickness = {
        "chest": (rng.uniform(0.5, 0.7), rng.uniform(0.4, 0.7), rng.uniform(0.06, 0.1)),
        "laptop": (rng.uniform(0.65, 0.75), rng.uniform(0.04, 0.06), rng.uniform(0.03, 0.04)),
        "cabinet": (rng.uniform(0.4, 0.7), rng.uniform(0.8, 2.0), rng.uniform(0.04, 0.06)),
    }[kind]
    depth, height, thickness = width * depth, width * height, width * thickness
    builder, shapes = SkeletonBuilder(), []
    root = builder.add("base", None, UP * 0.25 * height, width / 2)
    body = builder.add("body", root, UP * 0.5 * height, width / 2)
    # Edges rounded less than the hinged parts are thick, so their knuckles stay on the body.
    shapes.append(Box(body, UP * height / 2, np.array([width, height, depth]) / 2, np.eye(3),
                      0.3 * min(thickness, height)))
    opening = rng.uniform(0.0, 1.8)
    if kind == "cabinet":
        doors = (("door_left", 1.0), ("door_right", -1.0)) if rng.random() < 0.5 else (("door", 1.0),)
        span = width / len(doors)
        for name, sign in doors:
            pivot = np.array([sign * (width - thickness) / 2, height / 2, depth / 2 + 0.4 * thickness])
            swing = np.array([-sign * np.cos(opening), 0.0, np.sin(opening)]) * span
            hinge(builder, shapes, name, body, pivot, pivot + swing, UP, height * 0.95, thickness, tip=True)
    else:  # a lid or screen, hinged along the top of the back edge
        name = "lid" if kind == "chest" else "screen"
        pivot = np.array([0.0, height, -(depth - thickness) / 2])
        swing = np.array([0.0, np.sin(opening), np.cos(opening)]) * depth
        hinge(builder, shapes, name, body, pivot, pivot + swing, ACROSS, width, thickness, tip=True)
    return Draft(builder.skeleton(), shapes, "mechanism", blend=RIGID * thickness, tags=["object", kind])


def sample_shears(rng: np.random.Generator) -> Draft:
    """Scissors or pliers lying flat: two halves stacked on a screw, each a blade and a handle."""
    pliers = rng.random() < 0.4
    length = rng.uniform(0.12, 0.3)
    blade = length * (rng.uniform(0.2, 0.3) if pliers else rng.uniform(0.45, 0.6))
    thickness = length * rng.uniform(0.035, 0.05)
    blade_width = length * (rng.uniform(0.09, 0.13) if pliers else rng.uniform(0.06, 0.09))
    grip = length * rng.uniform(0.05, 0.08)
    opening, kink = rng.uniform(0.05, 0.6), rng.uniform(0.0, 0.3)
    builder, shapes = SkeletonBuilder(), []
    root = builder.add("pivot", None, np.zeros(3), blade_width / 2)
    shapes.append(Disc(root, np.zeros(3), UP, blade_width * 0.4, thickness * 1.1, thickness * 0.3))
    for side, sign in (("upper", 1.0), ("lower", -1.0)):
        pivot = sign * UP * thickness / 2
        toward = np.array([np.sin(sign * opening / 2), 0.0, np.cos(sign * opening / 2)])
        back = np.array([np.sin(sign * (opening / 2 + kink)), 0.0, -np.cos(sign * (opening / 2 + kink))])
        name = f"jaw_{side}" if pliers else f"blade_{side}"
        half = hinge(builder, shapes, name, root, pivot, pivot + toward * blade, UP, thickness, blade_width)
        handle_end = pivot + back * (length - blade)
        shapes.append(bar(half, pivot, handle_end, UP, thickness, grip))
        if not pliers:  # a finger ring
            shapes.append(Disc(half, handle_end, UP, grip * 1.6, thickness / 2, thickness * 0.2))
    kind = "pliers" if pliers else "scissors"
    return Draft(builder.skeleton(), shapes, "mechanism", blend=RIGID * thickness, tags=["object", kind])


def sample_vehicle(rng: np.random.Generator) -> Draft:
    """A car (chassis, cabin, four wheels, sometimes doors) or a cart (a tub, two or four wheels and
    a handle); wheels are joints at their hubs, turning about the model's left-right axis."""
    cart = rng.random() < 0.35
    length = rng.uniform(0.6, 1.5) if cart else rng.uniform(2.5, 5.0)
    width = length * rng.uniform(0.4, 0.55)
    wheel = length * (rng.uniform(0.12, 0.2) if cart else rng.uniform(0.1, 0.15))
    tread = length * rng.uniform(0.035, 0.06)
    chassis = length * rng.uniform(0.15, 0.22)
    centre = UP * (wheel * rng.uniform(0.5, 0.9) + chassis / 2)
    builder, shapes = SkeletonBuilder(), []
    root = builder.add("body", None, centre, width / 2)
    shapes.append(Box(root, centre, np.array([width, chassis, length]) / 2, np.eye(3), 0.15 * chassis))
    axles = {"": 0.0} if cart and rng.random() < 0.5 else {"front_": 0.32 * length, "rear_": -0.32 * length}
    for axle, z in axles.items():
        for side, sign in (("left", 1.0), ("right", -1.0)):
            hub = np.array([sign * (width + tread) / 2, wheel, z])
            joint = builder.add(f"wheel_{axle}{side}", root, hub, wheel)
            shapes.append(Disc(joint, hub, ACROSS, wheel, tread, 0.45 * tread))
    if cart:
        pivot = centre + np.array([0.0, chassis / 2, -length / 2])
        rise = rng.uniform(0.2, 1.0)
        end = pivot + np.array([0.0, np.sin(rise), -np.cos(rise)]) * length * rng.uniform(0.4, 0.7)
        hinge(builder, shapes, "handle", root, pivot, end, ACROSS, width * 0.6, tread, tip=True)
        return Draft(builder.skeleton(), shapes, "mechanism", blend=RIGID * tread, tags=["toy", "cart"])

    cabin = np.array([width * 0.85, chassis * rng.uniform(0.7, 1.1), length * rng.uniform(0.4, 0.6)])
    cabin_centre = centre + np.array([0.0, (chassis + cabin[1]) / 2, length * rng.uniform(-0.15, 0.05)])
    shapes.append(Box(root, cabin_centre, cabin / 2, np.eye(3), 0.2 * cabin[1]))
    if rng.random() < 0.5:
        opening = rng.uniform(0.0, 1.2)
        for side, sign in (("left", 1.0), ("right", -1.0)):
            pivot = centre + np.array([sign * width / 2, 0.0, cabin_centre[2] + cabin[2] / 2])
            swing = np.array([sign * np.sin(opening), 0.0, -np.cos(opening)]) * cabin[2] * 0.5
            hinge(builder, shapes, f"door_{side}", root, pivot, pivot + swing, UP, chassis * 0.9, tread, tip=True)
    return Draft(builder.skeleton(), shapes, "mechanism", blend=RIGID * tread, tags=["vehicle", "car"])


def sample_flail(rng: np.random.Generator) -> Draft:
    """A flail (handle, chain, spiked ball) or nunchaku (two sticks and a short chain)."""
    nunchaku = rng.random() < 0.4
    handle = rng.uniform(0.25, 0.5)
    radius = handle * rng.uniform(0.06, 0.09)
    link = handle * rng.uniform(0.03, 0.04)
    builder = SkeletonBuilder()
    root = builder.add("handle", None, np.zeros(3), radius)
    top = UP * handle
    count = int(rng.integers(2, 5) if nunchaku else rng.integers(3, 9))
    points = curve(top, UP, handle * rng.uniform(0.2, 0.6 if nunchaku else 1.2), count,
                   rng.uniform(0.1, 0.4), -rng.uniform(0.0, 0.3), rng)
    # The handle is the first bone: the chain starts at its top.
    chain = builder.chain("chain", root, [top, *points[:-1]], link)
    end = builder.add("stick" if nunchaku else "ball", chain[-1], points[-1], radius)
    shapes = links(builder, [*chain, end], link, "links" if rng.random() < 0.6 else "rope")
    shapes.append(Capsule(root, np.zeros(3), top, radius, radius * 0.9))
    onward = unit(points[-1] - points[-2])
    if nunchaku:
        shapes.append(Capsule(end, points[-1], points[-1] + onward * handle, radius * 0.9, radius))
        return Draft(builder.skeleton(), shapes, "mechanism", blend=0.3 * link, tags=["weapon", "nunchaku"])
    ball = radius * rng.uniform(1.6, 3.0)
    centre = points[-1] + onward * ball * 0.8
    shapes.append(Ellipsoid(end, centre, np.full(3, ball), np.eye(3)))
    for _ in range(int(rng.integers(0, 11))):
        spike = unit(rng.normal(size=3))
        shapes.append(Capsule(end, centre, centre + spike * ball * 1.5, ball * 0.3, link))
    return Draft(builder.skeleton(), shapes, "mechanism", blend=0.3 * link, tags=["weapon", "flail"])


def sample_robot(rng: np.random.Generator) -> Draft:
    """A boxy robot toy: hips, torso and head, arms of shoulder, elbow and hand, legs of hip, knee and foot."""
    height = rng.uniform(0.2, 2.0)
    limb = height * rng.uniform(0.06, 0.09)
    leg = height * rng.uniform(0.3, 0.42)
    torso = height * rng.uniform(0.25, 0.33)
    head = height * rng.uniform(0.12, 0.2)
    shoulders, hips = height * rng.uniform(0.12, 0.18), height * rng.uniform(0.05, 0.08)
    waist = UP * (leg + limb)
    neck = waist + UP * torso
    builder, shapes = SkeletonBuilder(), []
    root = builder.add("hips", None, waist, limb)
    shapes.append(Box(root, waist, np.array([hips + limb, limb, limb * 1.2]), np.eye(3), 0.2 * limb))
    chest = builder.add("torso", root, waist + UP * limb * 0.5, limb)
    chest_depth = torso * rng.uniform(0.4, 0.6)
    shapes.append(Box(chest, waist + UP * torso / 2, np.array([shoulders, torso / 2, chest_depth / 2]),
                      np.eye(3), 0.1 * chest_depth))
    skull = builder.add("head", chest, neck - UP * 0.15 * head, head / 2)
    head_size = np.array([rng.uniform(0.8, 1.3), 1.0, rng.uniform(0.8, 1.1)]) * head / 2
    shapes.append(Box(skull, neck + UP * head / 2, head_size, np.eye(3), 0.2 * head_size.min()))
    if rng.random() < 0.5:
        base = neck + UP * head * 0.9
        antenna = builder.add("antenna", skull, base, limb * 0.3)
        tip = base + splay(UP, rng.uniform(0.0, 0.5), rng) * head * rng.uniform(0.4, 0.8)
        shapes.append(Capsule(antenna, base, tip, limb * 0.3, limb * 0.3))
        shapes.append(Ellipsoid(antenna, tip, np.full(3, limb * 0.6), np.eye(3)))
    droop, upper, fore = rng.uniform(0.2, 1.3), leg * rng.uniform(0.4, 0.55), leg * rng.uniform(0.4, 0.55)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        reach = np.array([sign * np.cos(droop), -np.sin(droop), 0.0])
        shoulder = neck + np.array([sign * (shoulders + limb / 2), -limb, 0.0])
        arm = np.array([shoulder, shoulder + reach * upper, shoulder + reach * (upper + fore)])
        elbow = linkage(builder, shapes, [f"shoulder_{side}", f"elbow_{side}"], chest, arm, FORWARD, limb, limb)
        hinge(builder, shapes, f"hand_{side}", elbow[-1], arm[-1], arm[-1] + reach * limb * 1.5,
              FORWARD, limb * 1.3, limb * 0.8)
        hip = waist + np.array([sign * hips, -limb / 2, 0.0])
        legs = np.array([hip, hip - UP * leg / 2, np.array([hip[0], limb / 2, 0.0])])
        knee = linkage(builder, shapes, [f"hip_{side}", f"knee_{side}"], root, legs, ACROSS, limb * 1.1, limb * 1.1)
        hinge(builder, shapes, f"foot_{side}", knee[-1], legs[-1], legs[-1] + FORWARD * limb * 2,
              ACROSS, limb * 1.4, limb)
    return Draft(builder.skeleton(), shapes, "mechanism", blend=RIGID * limb, tags=["toy", "robot"])


MECHANISMS: Generators = {
    "lamp": (sample_lamp, 0.1),
    "robot_arm": (sample_robot_arm, 0.1),
    "chain": (sample_chain, 0.1),
    "hinged": (sample_hinged, 0.15),
    "shears": (sample_shears, 0.1),
    "vehicle": (sample_vehicle, 0.15),
    "flail": (sample_flail, 0.15),
    "robot": (sample_robot, 0.15),
}
