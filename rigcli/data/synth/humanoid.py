"""Procedural humanoids: people, animal-headed folk and robots, dressed, armed and posed.

A figure is built in the T pose with its left side (+X) only: the body, then accessories (hair,
tails, wings, capes, skirts, clothes). Posing turns the arm and leg subtrees, joints and shapes
alike, about their joints; mirroring then copies every `left_*` joint and its shapes onto the right,
so the skeleton is exactly symmetric. Only what is held (a weapon, a shield) is one-sided.
Lengths below are fractions of the body below the head (`Body.trunk`), so a chibi's arms reach as
far down its body as an adult's do.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from rigcli.data.synth.body import Box, Capsule, Disc, Ellipsoid, Shape
from rigcli.data.synth.draft import Draft, SkeletonBuilder
from rigcli.geometry import unit

X, Y, Z = np.eye(3)
MIRROR = np.diag([-1.0, 1.0, 1.0])  # the left side (+X) onto the right
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
POSES = ("t_pose", "a_pose", "relaxed_pose")
THINNEST = 0.012  # of the trunk: about the thinnest radius the ~96-voxel mesher keeps whole


@dataclass(frozen=True)
class Body:
    """A humanoid's proportions, joint counts and pose; the defaults are a plain adult mannequin."""

    height: float = 1.7
    head: float = 0.13  # head height / height: 0.13 adult, 0.17 child, 0.22-0.33 chibi
    legs: float = 0.57  # hip joint height / trunk
    arms: float = 0.36  # shoulder to wrist / trunk
    shoulders: float = 0.12  # shoulder joint from the midline / trunk
    hips: float = 0.065  # hip joint from the midline / trunk
    girth: float = 1.0  # limbs and torso: thin 0.75 .. muscular 1.45
    hands: float = 1.0  # hand size: fingers need big (cartoon) hands to be resolved
    feminine: float = 0.0  # 0..1: narrower waist, wider hips, a bust
    belly: float = 0.0  # 0..1
    spine: int = 3  # joints between the hips and the neck
    neck: int = 1
    clavicles: bool = False
    hand: str = "mitten"  # "fingers" (3 joints x 5), "mitten" (a hand joint) or "fist" (none)
    arm_drop: float = 0.0  # degrees below horizontal: 0 T pose, 30-50 A pose, 70-85 relaxed
    elbow_bend: float = 0.0  # degrees
    knee_bend: float = 0.0  # degrees
    kind: str = "human"  # "human", "animal" (a snout, animal ears) or "robot" (plated, boxy)

    @property
    def trunk(self) -> float:
        """Height of the body below the head."""
        return self.height * (1 - self.head)

    @property
    def hips_y(self) -> float:
        return self.legs * self.trunk

    @property
    def torso_top(self) -> float:
        """Height of the base of the neck."""
        return self.trunk * (0.95 - 0.025 * self.neck if self.neck else 0.98)

    @property
    def pelvis(self) -> np.ndarray:
        """Half width and half depth of the pelvis, which skirts and belts wrap."""
        width = (self.hips * (1 + 0.25 * self.feminine) + 0.05 * self.girth) * self.trunk
        return np.array([width, 0.075 * self.trunk * self.girth])


class Figure:
    """A humanoid under construction: its skeleton, the shapes each joint owns, and the joints whose
    incoming bone is drawn by shapes of their own rather than a capsule."""

    def __init__(self) -> None:
        self.skeleton = SkeletonBuilder()
        self.shapes: list[Shape] = []
        self.drawn: set[int] = set()

    def __getitem__(self, name: str) -> int:
        return self.skeleton.names.index(name)

    def at(self, name: str) -> np.ndarray:
        return self.skeleton.positions[self[name]]

    def radius(self, name: str) -> float:
        return self.skeleton.radii[self[name]]

    def add(self, name: str, parent: str | None, position, radius: float) -> int:
        return self.skeleton.add(name, None if parent is None else self[parent], position, radius)

    def joint_count(self) -> int:
        """Joints once mirrored."""
        return sum(2 if name.startswith("left_") else 1 for name in self.skeleton.names)

    def chain(self, name: str, parent: str, points: np.ndarray, radii, capsules: bool = True) -> list[int]:
        """Joints at `points[:-1]`, the last owning the segment to the tip `points[-1]`.

        The attaching bone from `parent` lies inside the parent's body and gets no capsule; the
        chain's own segments get capsules unless the caller draws them (cloth, hair sheets).
        """
        radii = np.broadcast_to(np.asarray(radii, np.float64), len(points))
        joints = self.skeleton.chain(name, self[parent], points[:-1], radii[:-1])
        self.drawn.update(joints if not capsules else joints[:1])
        if capsules:
            self.shapes.append(Capsule(joints[-1], points[-2], points[-1], radii[-2], radii[-1]))
        return joints

    def subtree(self, joint: int) -> list[int]:
        """`joint` and its descendants (parents always come before their children)."""
        inside = {joint}
        for child in range(joint + 1, len(self.skeleton.parents)):
            if self.skeleton.parents[child] in inside:
                inside.add(child)
        return sorted(inside)

    def turn(self, name: str, rotation: np.ndarray) -> None:
        """Rotate everything below joint `name` about it: joints and the shapes they own."""
        joint = self[name]
        pivot = self.skeleton.positions[joint]
        moved = self.subtree(joint)
        for j in moved:
            self.skeleton.positions[j] = pivot + rotation @ (self.skeleton.positions[j] - pivot)
        self.shapes = [transformed(s, rotation, pivot) if s.joint in moved else s for s in self.shapes]

    def mirror(self) -> None:
        """Copy every `left_*` joint, and the shapes it owns, onto the right side."""
        copies: dict[int, int] = {}
        skeleton = self.skeleton
        for joint, name in enumerate(list(skeleton.names)):
            if name.startswith("left_"):
                parent = skeleton.parents[joint]
                copies[joint] = skeleton.add(
                    "right_" + name[len("left_"):], copies.get(parent, parent),
                    MIRROR @ skeleton.positions[joint], skeleton.radii[joint],
                )
        self.drawn |= {copies[j] for j in self.drawn if j in copies}
        self.shapes += [
            transformed(s, MIRROR, np.zeros(3), copies[s.joint]) for s in self.shapes if s.joint in copies
        ]


def transformed(shape: Shape, matrix: np.ndarray, pivot: np.ndarray, joint: int | None = None) -> Shape:
    """`shape` moved by `p -> pivot + matrix (p - pivot)` (a rotation or a mirror), optionally re-owned."""
    joint = shape.joint if joint is None else joint

    def move(point: np.ndarray) -> np.ndarray:
        return pivot + matrix @ (point - pivot)

    if isinstance(shape, Capsule):
        return replace(shape, joint=joint, start=move(shape.start), end=move(shape.end))
    if isinstance(shape, Disc):
        return replace(shape, joint=joint, center=move(shape.center), normal=matrix @ shape.normal)
    return replace(shape, joint=joint, center=move(shape.center), rotation=matrix @ shape.rotation)


def thick(body: Body, radii: np.ndarray) -> np.ndarray:
    """`radii` raised to what the mesher can resolve."""
    return np.maximum(radii, THINNEST * body.trunk)


def orthogonal(vector: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The part of `vector` perpendicular to unit `axis`."""
    return vector - (vector @ axis) * axis


def lerp(a, b, t: float):
    return a + (b - a) * t


def frame(along: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Rotation with columns (side, along, normal): `side` made perpendicular to `along`."""
    along = unit(along)
    side = unit(orthogonal(side, along))
    return np.stack([side, along, np.cross(side, along)], axis=1)


def rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(degrees) * unit(np.asarray(axis, np.float64))).as_matrix()


def arc(start: np.ndarray, direction, length: float, segments: int, axis, bend: float) -> np.ndarray:
    """`segments + 1` points from `start`, equal steps totalling `length`, each turned `bend`
    degrees about `axis` from the one before: tails sag, horns curl, capes hang."""
    turn = rotation(axis, bend)
    step = unit(np.asarray(direction, np.float64)) * length / segments
    points = [np.asarray(start, np.float64)]
    for _ in range(segments):
        points.append(points[-1] + step)
        step = turn @ step
    return np.array(points)


def blob(joint: int, center, radii) -> Ellipsoid:
    """An axis-aligned ellipsoid; a sphere when `radii` is one number."""
    radii = np.broadcast_to(np.asarray(radii, np.float64), 3).copy()
    return Ellipsoid(joint, np.asarray(center, np.float64), radii, np.eye(3))


def slab(joint: int, start: np.ndarray, end: np.ndarray, width: float, thickness: float, side) -> Box:
    """A flat rounded plate from `start` to `end`, `width` across along `side`: cloth, membranes, blades."""
    half = np.array([width / 2, np.linalg.norm(end - start) / 2 + thickness, thickness])
    return Box(joint, (start + end) / 2, half, frame(end - start, np.asarray(side, np.float64)), thickness)


def robotic(shape: Shape) -> list[Shape]:
    """A shape as a robot's part: capsules become plates with a ball joint, ellipsoids boxes."""
    if isinstance(shape, Capsule):
        radius = min(shape.radius_start, shape.radius_end)
        side = X if abs(unit(shape.end - shape.start) @ X) < 0.9 else Z
        plate = slab(shape.joint, shape.start, shape.end, 2 * radius, 0.85 * radius, side)
        ball = blob(shape.joint, shape.start, shape.radius_start)
        return [replace(plate, rounding=0.3 * radius), ball]
    if isinstance(shape, Ellipsoid):
        return [Box(shape.joint, shape.center, 0.9 * shape.radii, shape.rotation, 0.2 * shape.radii.min())]
    return [shape]


# --- the body ---------------------------------------------------------------------------------


def torso(figure: Figure, body: Body) -> None:
    """Hips (the root), the spine and neck chains, and the torso's ellipsoids.

    The torso is cut into one slice per joint from the hips up, each owned by the joint below it
    (the joint whose turn moves it), so every spine joint has skin of its own.
    """
    trunk, g, f = body.trunk, body.girth, body.feminine
    length = body.torso_top - body.hips_y
    chest_width = body.shoulders * trunk * (1.0 - 0.1 * f)
    hips_width, depth = body.pelvis
    waist_width = lerp(hips_width, chest_width, 0.5) * (1 - 0.2 * f) + 0.04 * trunk * body.belly

    figure.add("hips", None, (0, body.hips_y, 0), 0.07 * trunk * g)
    cuts = np.linspace(0, 1, body.spine + 2)  # hips, spine joints, base of the neck
    spine = [(0, body.hips_y + t * length, -0.01 * trunk) for t in cuts[1:-1]]
    figure.skeleton.chain("spine", figure["hips"], spine, 0.06 * trunk * g)
    chest = f"spine{body.spine}"
    neck = [(0, y, 0) for y in np.linspace(body.torso_top, trunk, body.neck + 1)[:-1]]
    figure.skeleton.chain("neck", figure[chest], neck, 0.035 * trunk * (0.6 + 0.4 * g))
    figure.add("head", f"neck{body.neck}" if body.neck else chest, (0, trunk, 0.01 * trunk), 0.035 * trunk)

    pelvis = (hips_width, 0.12 * trunk, depth * (1 + 0.1 * f))
    figure.shapes.append(blob(figure["hips"], (0, body.hips_y + 0.01 * trunk, 0), pelvis))
    widths = [hips_width, waist_width, chest_width, 0.9 * chest_width]
    for owner, (low, high) in enumerate(zip(cuts[:-1], cuts[1:])):  # joint k owns slice k
        middle = (low + high) / 2
        # Slices overlap for a smooth union, but stop at the base of the neck, which the neck owns.
        bottom, top = low - 0.45 * (high - low), min(high + 0.45 * (high - low), 1.05)
        bulge = (1 - 0.1 * f) + body.belly * np.exp(-(((middle - 0.3) / 0.2) ** 2))
        radii = (np.interp(middle, [0, 0.35, 0.75, 1], widths), (top - bottom) / 2 * length, depth * bulge)
        figure.shapes.append(blob(owner, (0, body.hips_y + (top + bottom) / 2 * length, 0), radii))
    if f > 0.3:
        for sign in (1, -1):
            center = (sign * 0.45 * chest_width, body.hips_y + 0.7 * length, 0.7 * depth)
            figure.shapes.append(blob(figure[chest], center, 0.05 * trunk * f * (0.8 + 0.4 * g)))


def head(figure: Figure, body: Body) -> None:
    """The skull, a nose (or a snout) and human ears; the head joint sits at the base of the skull."""
    size = body.head * body.height
    base = figure.at("head")
    owner = figure["head"]
    width = 0.4 * size * (1.1 if body.kind == "animal" else 1.0)
    skull = (width, 0.52 * size, 0.48 * size)
    figure.shapes.append(blob(owner, base + np.array([0, 0.52, 0.04]) * size, skull))
    if body.kind == "animal":
        snout = blob(owner, base + np.array([0, 0.38, 0.42]) * size, np.array([0.2, 0.16, 0.32]) * size)
        figure.shapes += [snout, blob(owner, base + np.array([0, 0.44, 0.72]) * size, 0.06 * size)]
    elif body.kind == "human":
        nose = blob(owner, base + np.array([0, 0.45, 0.5]) * size, np.array([0.05, 0.08, 0.06]) * size)
        ear = blob(owner, base + (0.95 * width, 0.5 * size, 0), np.array([0.05, 0.12, 0.08]) * size)
        figure.shapes += [nose, ear, transformed(ear, MIRROR, np.zeros(3))]


def jaw(figure: Figure, body: Body) -> None:
    """A jaw joint behind the cheeks owning the chin (or the lower snout)."""
    size = body.head * body.height
    pivot = figure.at("head") + (0, 0.35 * size, 0.05 * size)
    joint = figure.add("jaw", "head", pivot, 0.05 * size)
    reach = 0.55 if body.kind == "animal" else 0.32
    chin = pivot + (0, -0.2 * size, reach * size)
    figure.shapes.append(Capsule(joint, pivot, chin, 0.14 * size, 0.1 * size))


def arm(figure: Figure, body: Body) -> None:
    """The left arm along +X with its hand, palm down, thumb forward."""
    trunk, g = body.trunk, body.girth
    shoulder = np.array([body.shoulders * trunk, body.torso_top - 0.04 * trunk, -0.01 * trunk])
    radii = np.array([0.046, 0.035, 0.027]) * trunk * g
    parent = f"spine{body.spine}"
    if body.clavicles:
        clavicle = shoulder * (0.2, 1, 1) + (0, 0, 0.02 * trunk)
        joint = figure.add("left_clavicle", parent, clavicle, 0.04 * trunk * g)
        trapezius = np.array([0.5 * (shoulder - clavicle)[0], 0.035 * trunk * g, 0.04 * trunk * g])
        figure.shapes.append(blob(joint, lerp(clavicle, shoulder, 0.5) + 0.02 * trunk * Y, trapezius))
        parent = "left_clavicle"
    upper = 0.53 * body.arms * trunk
    figure.add("left_shoulder", parent, shoulder, radii[0])
    figure.add("left_elbow", "left_shoulder", shoulder + upper * X, radii[1])
    wrist = shoulder + body.arms * trunk * X
    figure.add("left_wrist", "left_elbow", wrist, radii[2])
    hand(figure, body, wrist, radii[2])


def hand(figure: Figure, body: Body, wrist: np.ndarray, radius: float) -> None:
    """A palm owned by the wrist, then five 3-joint fingers, a mitten (one hand joint) or a fist."""
    scale = body.trunk * body.hands
    palm = 0.055 * scale
    finger = max(0.009 * scale * np.sqrt(body.girth), THINNEST * body.trunk)
    spacing = 2 * finger + 0.6 * blend(body)  # gaps wider than the blend keep fingers apart
    width = max(3 * spacing + 2 * finger, 2.2 * radius)
    owner = figure["left_wrist"]
    half = np.array([palm / 2, 1.3 * finger, width / 2])
    figure.shapes.append(Box(owner, wrist + palm / 2 * X, half, np.eye(3), 1.2 * finger))
    if body.hand == "fingers":
        for i, name in enumerate(FINGERS[1:]):
            side = (1.5 - i) * spacing
            knuckle = wrist + (palm, 0, side)
            length = 0.05 * scale * (1.0, 1.08, 1.0, 0.8)[i]
            points = arc(knuckle, X + 0.8 * side / width * Z, length, 3, -Z, 8)
            figure.chain(f"left_{name}", "left_wrist", points, np.linspace(finger, 0.85 * finger, 4))
        base = wrist + (0.3 * palm, -0.5 * finger, width / 2 - finger)
        points = arc(base, (0.45, -0.35, 0.8), 0.055 * scale, 3, -Y, 12)
        figure.chain("left_thumb", "left_wrist", points, np.linspace(1.15 * finger, finger, 4))
    elif body.hand == "mitten":
        knuckles = wrist + palm * X
        joint = figure.add("left_hand", "left_wrist", knuckles, 1.3 * finger)
        radii = np.array([0.025 * scale, 1.4 * finger, width / 2])
        figure.shapes.append(blob(joint, knuckles + 0.02 * scale * X, radii))
        thumb = wrist + (0.4 * palm, -finger, 0.45 * width)
        tip = thumb + 0.035 * scale * unit(np.array([1, -0.3, 0.8]))
        figure.shapes.append(Capsule(owner, thumb, tip, 1.3 * finger, finger))
    else:
        radii = np.array([0.7 * palm, 2.2 * finger, width / 2])
        figure.shapes.append(blob(owner, wrist + 0.7 * palm * X, radii))


def leg(figure: Figure, body: Body) -> None:
    """The left leg: hip, knee, ankle and toe, the foot pointing forward."""
    trunk, g = body.trunk, body.girth
    hips_y = body.hips_y
    x = body.hips * trunk * (1 + 0.15 * body.feminine)
    radii = np.array([0.058, 0.04, 0.028, 0.024]) * trunk * g
    ankle_y = 0.045 * trunk
    knee_y = lerp(ankle_y, hips_y, 0.52)
    foot = 0.16 * trunk * (0.8 + 0.2 * g)
    figure.add("left_hip", "hips", (x, hips_y - 0.04 * trunk, 0), radii[0])
    figure.add("left_knee", "left_hip", (x, knee_y, 0.012 * trunk), radii[1])
    figure.add("left_ankle", "left_knee", (x, ankle_y, -0.01 * trunk), radii[2])
    toe = figure.add("left_toe", "left_ankle", (x, 0.4 * ankle_y, 0.6 * foot), radii[3])
    tip = np.array([x, 0.4 * ankle_y, 0.9 * foot])
    figure.shapes.append(Capsule(toe, figure.at("left_toe"), tip, radii[3], 0.8 * radii[3]))


def pose(figure: Figure, body: Body) -> None:
    """Lower the left arm about the shoulder, bend the elbow forward and the knee."""
    figure.turn("left_shoulder", rotation(Z, -body.arm_drop))
    upper = figure.at("left_elbow") - figure.at("left_shoulder")
    figure.turn("left_elbow", rotation(np.cross(upper, Z), body.elbow_bend))
    figure.turn("left_hip", rotation(X, -body.knee_bend))
    figure.turn("left_knee", rotation(X, 2 * body.knee_bend))
    figure.turn("left_ankle", rotation(X, -body.knee_bend))


# --- accessories: chains ------------------------------------------------------------------------


def hair(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A hair cap on the skull, and a ponytail, two pigtails or long hair down the back."""
    size = body.head * body.height
    top = figure.at("head") + (0, 0.55 * size, -0.02 * size)
    cap = np.array([0.43, 0.5, 0.52]) * size * rng.uniform(1.0, 1.12)
    figure.shapes.append(blob(figure["head"], top, cap))
    style = rng.choice(["cap", "ponytail", "pigtails", "long"], p=[0.3, 0.3, 0.2, 0.2])
    count = int(rng.integers(3, 6))
    length = size * rng.uniform(0.8, 1.8)
    radius = max(size * rng.uniform(0.07, 0.11), 2 * THINNEST * body.trunk)
    if style == "ponytail":
        root = figure.at("head") + (0, 0.75 * size, -0.4 * size)
        points = arc(root, (0, -0.3, -1), length, count, X, -25)
        figure.chain("ponytail", "head", points, np.linspace(radius, 0.5 * radius, count + 1))
    elif style == "pigtails":
        root = figure.at("head") + (0.35 * size, 0.6 * size, -0.2 * size)
        points = arc(root, (1, -0.5, -0.3), length, count, Z, -20)
        figure.chain("left_pigtail", "head", points, np.linspace(radius, 0.5 * radius, count + 1))
    elif style == "long":
        root = figure.at("head") + (0, 0.55 * size, -0.42 * size)
        points = arc(root, (0, -1, -0.25), length, count, X, -4)
        joints = figure.chain("hair", "head", points, 0.0, capsules=False)
        thin = 0.03 * body.trunk
        figure.shapes += [slab(j, a, b, 0.75 * size, thin, X) for j, a, b in zip(joints, points, points[1:])]
    return [f"hair_{style}"]


def tail(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A tapering chain from the back of the pelvis, sagging or curling up."""
    trunk = body.trunk
    count = int(rng.integers(3, 8))
    root = figure.at("hips") + (0, -0.02 * trunk, -0.07 * trunk * body.girth)
    length = trunk * rng.uniform(0.35, 0.7)
    points = arc(root, (0, rng.uniform(-0.8, 0.1), -1), length, count, X, rng.uniform(-5, 25))  # up or down
    radius = trunk * rng.uniform(0.025, 0.05)
    figure.chain("tail", "hips", points, np.linspace(radius, 0.35 * radius, count + 1))
    return ["tail"]


def head_chains(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """Animal ears, horns or (for robots) an antenna: short chains on the skull."""
    size = body.head * body.height
    head_at = figure.at("head")
    if body.kind == "robot":
        points = arc(head_at + (0.25 * size, 0.9 * size, 0), (0.3, 1, 0), 0.5 * size, 2, Z, 0)
        figure.chain("left_antenna", "head", points, thick(body, np.array([0.05, 0.03, 0.04]) * size))
        return ["antenna"]
    if body.kind == "animal" or rng.random() < 0.4:
        length = size * rng.uniform(0.3, 0.7)
        points = arc(head_at + (0.25 * size, 0.9 * size, -0.05 * size), (0.5, 1, -0.1), length, 2, Z, -15)
        figure.chain("left_ear", "head", points, thick(body, np.array([0.12, 0.08, 0.02]) * size))
        return ["ears"]
    length = size * rng.uniform(0.4, 0.9)
    root = head_at + np.array([0.22, 0.85, 0.15]) * size
    points = arc(root, (0.6, 1, 0.3), length, 3, X, -rng.uniform(15, 35))  # curling back
    figure.chain("left_horn", "head", points, thick(body, np.array([0.09, 0.07, 0.045, 0.015]) * size))
    return ["horns"]


def wings(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A wing chain from the upper back with a flat membrane (or feather) panel under each segment."""
    trunk = body.trunk
    chest = f"spine{body.spine}"
    count = int(rng.integers(3, 5))
    span = trunk * rng.uniform(0.5, 0.8)
    root = np.array([0.05 * trunk, body.torso_top - 0.1 * trunk, -0.06 * trunk * body.girth])
    points = arc(root, (1, rng.uniform(0.3, 0.9), -0.6), span, count, -Z, rng.uniform(10, 25))
    radius = 0.018 * trunk
    joints = figure.chain("left_wing", chest, points, np.linspace(1.4 * radius, radius, count + 1))
    depth = span * rng.uniform(0.4, 0.7) * np.linspace(1.0, 0.4, count)
    for joint, start, end, reach in zip(joints, points, points[1:], depth):
        middle, along = (start + end) / 2, unit(end - start)
        hang = middle - reach * unit(orthogonal(Y, along))
        figure.shapes.append(slab(joint, middle, hang, np.linalg.norm(end - start), 0.6 * radius, along))
    return ["wings"]


def cape(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A chain down the back from between the shoulders, a widening cloth panel per segment."""
    trunk = body.trunk
    chest = f"spine{body.spine}"
    count = int(rng.integers(3, 6))
    root = np.array([0, body.torso_top - 0.02 * trunk, -0.07 * trunk * body.girth])
    length = root[1] - body.hips_y * rng.uniform(0.1, 0.7)
    points = arc(root, (0, -1, -0.12), length, count, X, -3)
    joints = figure.chain("cape", chest, points, 0.0, capsules=False)
    widths = 2 * body.shoulders * trunk * np.linspace(1.0, rng.uniform(1.2, 1.7), count)
    segments = zip(joints, points, points[1:], widths)
    figure.shapes += [slab(j, a, b, w, 0.014 * trunk, X) for j, a, b, w in segments]
    return ["cape"]


def skirt(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """Panels hanging from a ring round the hips, each a short chain: a skirt, or coat tails behind."""
    trunk = body.trunk
    coat = rng.random() < 0.4
    name = "coat" if coat else "skirt"
    places = {"back": 150.0} if coat else dict(zip(("front", "side", "back"), (30.0, 90.0, 150.0)))
    if not coat and rng.random() < 0.5:
        places = {"front": 45.0, "back": 135.0}
    count = int(rng.integers(2, 4))
    hips = figure.at("hips")
    width, depth = body.pelvis * 1.05
    length = body.hips_y * rng.uniform(0.35, 0.75)
    flare = rng.uniform(0.05, 0.3)
    for place, angle in places.items():
        a = np.radians(angle)
        outward = np.array([np.sin(a) * width, 0, np.cos(a) * depth])
        tangent = np.array([np.cos(a) * width, 0, -np.sin(a) * depth])
        root = hips + 0.85 * outward - (0, 0.04 * trunk, 0)
        points = arc(root, -Y + flare * unit(outward), length, count, tangent, 0)
        joints = figure.chain(f"left_{name}_{place}", "hips", points, 0.0, capsules=False)
        # Overlapping panels, widening as they flare, close the skirt.
        share = 1.3 * np.linalg.norm(tangent) * np.radians(180 / len(places))
        segments = zip(joints, points, points[1:], share * np.linspace(1, 1 + flare, count))
        figure.shapes += [slab(j, p, q, w, 0.013 * trunk, tangent) for j, p, q, w in segments]
    return [name]


# --- accessories: shapes owned by body joints -----------------------------------------------------


def clothes(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """Shells slightly larger than the limbs they cover, owned by the same joints: the step where
    each ends is a sleeve, a trouser leg or a boot top. Also a belt and shoulder pads."""
    tags = []

    def shell(owner: str, child: str, reach: float, scale: float, start: float = 0.0) -> None:
        a, b = figure.at(owner), figure.at(child)
        ra, rb = figure.radius(owner), figure.radius(child)
        radii = scale * lerp(ra, rb, start), scale * lerp(ra, rb, reach)
        figure.shapes.append(Capsule(figure[owner], lerp(a, b, start), lerp(a, b, reach), *radii))

    if rng.random() < 0.7:
        shell("left_shoulder", "left_elbow", rng.uniform(0.3, 1.0), rng.uniform(1.12, 1.3))
        tags.append("sleeves")
    if rng.random() < 0.7:
        shell("left_hip", "left_knee", rng.uniform(0.5, 1.0), rng.uniform(1.08, 1.2))
        if rng.random() < 0.6:
            shell("left_knee", "left_ankle", 0.95, rng.uniform(1.15, 1.3))
        tags.append("trousers")
    if rng.random() < 0.4:
        shell("left_knee", "left_ankle", 1.0, rng.uniform(1.35, 1.6), start=rng.uniform(0.3, 0.6))
        ankle, toe, r = figure.at("left_ankle"), figure.at("left_toe"), figure.radius("left_toe")
        figure.shapes.append(slab(figure["left_ankle"], ankle, lerp(ankle, toe, 1.3), 2.6 * r, 1.3 * r, X))
        tags.append("boots")
    if rng.random() < 0.3:
        shell("left_elbow", "left_wrist", 1.0, rng.uniform(1.25, 1.45), start=rng.uniform(0.4, 0.7))
        tags.append("bracers")
    if rng.random() < 0.4:
        width, depth = body.pelvis * 1.1
        radii = np.array([width, 0.025 * body.trunk, depth])
        figure.shapes.append(blob(figure["hips"], figure.at("hips") + 0.06 * body.trunk * Y, radii))
        tags.append("belt")
    if rng.random() < 0.25:
        r = figure.radius("left_shoulder")
        center = figure.at("left_shoulder") + (0.3 * r, 0.7 * r, 0)
        figure.shapes.append(blob(figure["left_shoulder"], center, np.array([1.7, 0.9, 1.6]) * r))
        tags.append("shoulder_pads")
    return tags


def headwear(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A helmet, a brimmed hat or a pointed hat, owned by the head."""
    size = body.head * body.height
    owner, base = figure["head"], figure.at("head")
    style = rng.choice(["helmet", "hat", "pointed_hat"])
    if style == "helmet":
        radii = np.array([0.46, 0.42, 0.53]) * size
        figure.shapes.append(blob(owner, base + (0, 0.66 * size, 0.02 * size), radii))
    else:
        brim = 0.6 * size * rng.uniform(0.9, 1.4)
        crown = base + (0, 0.9 * size, 0)
        figure.shapes.append(Disc(owner, crown, Y, brim, 0.02 * size, 0.015 * size))
        height = size * (rng.uniform(0.8, 1.3) if style == "pointed_hat" else rng.uniform(0.3, 0.5))
        tip = 0.05 * size if style == "pointed_hat" else 0.36 * size
        top = crown + height * unit(np.array([0, 1, -0.15]))
        figure.shapes.append(Capsule(owner, crown, top, 0.38 * size, tip))
    return [str(style)]


def backpack(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A box on the upper back, owned by the chest."""
    trunk = body.trunk
    half = np.array([0.09, 0.12, 0.05]) * trunk * rng.uniform(0.8, 1.3)
    center = np.array([0, body.torso_top - 0.15 * trunk, -0.07 * trunk * body.girth - half[2]])
    figure.shapes.append(Box(figure[f"spine{body.spine}"], center, half, np.eye(3), 0.3 * half[2]))
    return ["backpack"]


# --- held items: one-sided, added after mirroring -------------------------------------------------


def weapon(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A sword, a staff, an axe or a hammer gripped in the right hand, owned by its wrist."""
    trunk = body.trunk
    wrist, elbow = figure.at("right_wrist"), figure.at("right_elbow")
    along = unit(wrist - elbow)
    kind = rng.choice(["sword", "staff", "axe", "hammer"])
    # Held forward and tilted up (staffs most), as far up as a level forearm allows: a hanging arm
    # can only hold things forward.
    upright = (rng.uniform(2, 4) if kind == "staff" else rng.uniform(0.2, 0.8)) * (1 - abs(along[1]))
    grip = unit(orthogonal(Z, along) + upright * orthogonal(Y, along))
    hold = wrist + 0.03 * trunk * body.hands * along
    owner = figure["right_wrist"]
    radius = 1.4 * THINNEST * trunk
    if kind == "staff":
        length = trunk * rng.uniform(0.9, 1.2)
        top = hold + 0.6 * length * grip
        pole = Capsule(owner, top - length * grip, top, radius, radius)
        figure.shapes += [pole, blob(owner, top, 3 * radius)]
        return ["weapon", "staff"]
    handle = hold + grip * trunk * (0.1 if kind == "sword" else rng.uniform(0.3, 0.5))
    figure.shapes.append(Capsule(owner, hold - 0.08 * trunk * grip, handle, radius, radius))
    if kind == "sword":
        blade = trunk * rng.uniform(0.35, 0.6)
        figure.shapes.append(slab(owner, handle, handle + blade * grip, 0.05 * trunk, 0.6 * radius, along))
        guard = 0.07 * trunk * along
        figure.shapes.append(slab(owner, handle - guard, handle + guard, 1.5 * radius, radius, grip))
    else:
        half = np.array([0.03, 0.04 if kind == "hammer" else 0.06, 0.1 if kind == "axe" else 0.04]) * trunk
        figure.shapes.append(Box(owner, handle, half, frame(grip, along), 0.3 * half.min()))
    return ["weapon", str(kind)]


def shield(figure: Figure, body: Body, rng: np.random.Generator) -> list[str]:
    """A round shield strapped to the outside of the left forearm, owned by the elbow."""
    elbow, wrist = figure.at("left_elbow"), figure.at("left_wrist")
    along = unit(wrist - elbow)
    outward = unit(orthogonal(X + Y, along))
    radius = body.trunk * rng.uniform(0.14, 0.22)
    center = lerp(elbow, wrist, 0.55) + outward * (figure.radius("left_elbow") + 0.015 * body.trunk)
    thickness = 0.012 * body.trunk
    figure.shapes.append(Disc(figure["left_elbow"], center, outward, radius, thickness, 0.7 * thickness))
    return ["shield"]


# --- assembly -------------------------------------------------------------------------------------

# Accessories in the order they are considered, each with its chance for a human, an animal and a
# robot. Chains are skipped once a figure reaches its joint budget, so they do not pile up past ~70.
CHAINS = [(hair, (0.7, 0.3, 0.0)), (head_chains, (0.3, 1.0, 0.5)), (tail, (0.15, 0.75, 0.0)),
          (wings, (0.1, 0.1, 0.05)), (cape, (0.18, 0.12, 0.05)), (skirt, (0.2, 0.15, 0.0))]
DRESS = [(clothes, (0.85, 0.6, 0.0)), (headwear, (0.3, 0.2, 0.0)), (backpack, (0.1, 0.1, 0.1))]
HELD = [(weapon, (0.3, 0.3, 0.3)), (shield, (0.12, 0.12, 0.1))]
KINDS = ("human", "animal", "robot")
KIND_TAGS = {
    "human": ["human"], "animal": ["anthropomorphic", "animal"], "robot": ["anthropomorphic", "robot"],
}


def blend(body: Body) -> float:
    """How far shapes melt together: robots keep crisp seams."""
    return (0.006 if body.kind == "robot" else 0.011) * body.trunk


def figure_of(body: Body) -> Figure:
    """The body's skeleton and shapes in the T pose, left side only."""
    figure = Figure()
    torso(figure, body)
    head(figure, body)
    arm(figure, body)
    leg(figure, body)
    return figure


def draft_of(figure: Figure, body: Body, tags: list[str]) -> Draft:
    shapes = figure.skeleton.capsules(skip=frozenset(figure.drawn)) + figure.shapes
    if body.kind == "robot":
        shapes = [part for shape in shapes for part in robotic(shape)]
    return Draft(figure.skeleton.skeleton(), shapes, "humanoid", blend(body), tags)


def humanoid(height: float = 1.7) -> Draft:
    """A plain adult mannequin in the T pose, fingerless, `height` tall."""
    body = Body(height=height)
    figure = figure_of(body)
    figure.mirror()
    return draft_of(figure, body, ["character", "human", "t_pose"])


def sample_body(rng: np.random.Generator) -> Body:
    """Proportions drawn continuously around an adult, a child or a chibi; a random pose."""
    age = rng.choice(["adult", "child", "chibi"], p=[0.7, 0.15, 0.15])
    head_ratio, legs, height = {
        "adult": (rng.uniform(0.11, 0.145), rng.uniform(0.53, 0.63), rng.normal(1.72, 0.12)),
        "child": (rng.uniform(0.15, 0.19), rng.uniform(0.5, 0.56), rng.uniform(1.0, 1.45)),
        "chibi": (rng.uniform(0.22, 0.33), rng.uniform(0.38, 0.5), rng.uniform(0.7, 1.3)),
    }[age]
    feminine = float(rng.random() < 0.45) * rng.uniform(0.5, 1.0)
    girth = float(np.clip(rng.normal(1.0, 0.18), 0.72, 1.45)) * (1.15 if age == "chibi" else 1.0)
    hand = rng.choice(["fingers", "mitten", "fist"], p=[0.45, 0.3, 0.25])
    pose = rng.choice(POSES, p=[0.4, 0.35, 0.25])
    arm_drop = {"t_pose": 0.0, "a_pose": rng.uniform(30, 50), "relaxed_pose": rng.uniform(70, 82)}[pose]
    relaxed = pose == "relaxed_pose"
    return Body(
        height=height,
        head=head_ratio,
        legs=legs,
        arms=rng.uniform(0.33, 0.44) * (0.85 if age == "chibi" else 1.0),
        shoulders=rng.uniform(0.105, 0.14) * (1 - 0.1 * feminine) * girth ** 0.3,
        hips=rng.uniform(0.055, 0.075),
        girth=girth,
        hands=rng.uniform(1.25, 1.6) if hand == "fingers" else rng.uniform(1.0, 1.4),
        feminine=feminine,
        belly=max(0.0, rng.normal(0.0, 0.4)),
        spine=int(rng.integers(1, 4)),
        neck=int(rng.choice([0, 1, 2], p=[0.2, 0.6, 0.2] if age != "chibi" else [0.7, 0.3, 0.0])),
        clavicles=bool(rng.random() < 0.4),
        hand=str(hand),
        arm_drop=arm_drop,
        elbow_bend=rng.uniform(8, 25) if relaxed else 0.0,
        knee_bend=rng.uniform(3, 10) if relaxed else 0.0,
        kind=str(rng.choice(KINDS, p=[0.65, 0.2, 0.15])),
    )


def pose_name(body: Body) -> str:
    return "t_pose" if body.arm_drop == 0 else "a_pose" if body.arm_drop < 60 else "relaxed_pose"


def sample_humanoid(rng: np.random.Generator) -> Draft:
    """A random humanoid draft: a character, an animal-headed or a robot figure, with accessories."""
    body = sample_body(rng)
    kind = KINDS.index(body.kind)
    figure = figure_of(body)
    tags = ["character", *KIND_TAGS[body.kind], pose_name(body)]
    if body.hand == "fingers":
        tags.append("fingers")
    if rng.random() < 0.3:
        jaw(figure, body)
        tags.append("jaw")
    budget = rng.integers(35, 70)
    for feature, chances in CHAINS:
        if rng.random() < chances[kind] and figure.joint_count() < budget:
            tags += feature(figure, body, rng)
    for feature, chances in DRESS:
        if rng.random() < chances[kind]:
            tags += feature(figure, body, rng)
    pose(figure, body)
    figure.mirror()
    for feature, chances in HELD:
        if rng.random() < chances[kind]:
            tags += feature(figure, body, rng)
    return draft_of(figure, body, tags)
