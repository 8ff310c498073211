"""From a mesh to a skeleton in the mesh's own frame: its curve skeleton, thinned and moved by the
learned joint selector, rooted where the learned root finder says."""

from __future__ import annotations

import numpy as np

from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.sample import prepare_points
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import from_paper_frame, to_paper_frame, vertical_turns
from rigcli.skeleton.geometric import geometric_skeleton
from rigcli.skeleton.root import RootFinder, rooted
from rigcli.skeleton.select import Selector, joint_inputs, move_and_keep, turned_inputs


def turned_selector_states(
    mesh: Mesh,
    selector: Selector,
    turns: int,
    seed: int = 0,
    points: tuple[np.ndarray, UnitCube] | None = None,
    solid: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> tuple[np.ndarray, Skeleton, UnitCube]:
    """What the learned heads read of `mesh`, the selector reading it at `turns` turns about the
    vertical (`vertical_turns`, the first none) in one pass: its curve joints' selector states
    `(turns,J,width)` (the selector's own head, the root finder and the landmark finder read them),
    the curve skeleton unturned in the paper's frame, and the unit cube that maps it back. `points`
    and `solid` are the mesh's, where they are made already (see `selector_inputs`)."""
    cloud, curve, cube = selector_inputs(mesh, selector.config.points, seed, points, solid)
    inputs = joint_inputs(selector, curve, cloud, seed)
    turned = [turned_inputs(*inputs, turn) for turn in vertical_turns(turns)]
    return selector.hidden(*(np.stack(parts) for parts in zip(*turned))), curve, cube


def at_own_turn(states: tuple[np.ndarray, Skeleton, UnitCube]) -> tuple[np.ndarray, Skeleton, UnitCube]:
    """`turned_selector_states`' states `(J,width)` at the mesh's own turn (the first), with its curve and cube."""
    hidden, curve, cube = states
    return hidden[0], curve, cube


def learned_skeleton(
    selector: Selector, states: tuple[np.ndarray, Skeleton, UnitCube], root_finder: RootFinder | None = None,
    cloud: np.ndarray | None = None,
) -> Skeleton:
    """The curve skeleton of a mesh's selector states at its own turn (`at_own_turn`), kept to the
    joints the selector says an artist would place, each moved where it says, and rooted where
    `root_finder` says (else at the curve skeleton's root), in the mesh's frame. `cloud` is the
    selector's `prepare_points` `(N,6)`, which the root finder's surface stage reads."""
    hidden, curve, cube = states
    selected = move_and_keep(curve, *selector.decide(hidden), selector.config)
    if root_finder is not None:
        surface = None if cloud is None else to_paper_frame(cloud)
        selected = rooted(selected, root_finder.position(hidden, curve, surface), root_finder.config.snap)
    return Skeleton(cube.invert(from_paper_frame(selected.joints)), selected.parents, selected.names)


def selector_inputs(
    mesh: Mesh,
    count: int,
    seed: int = 0,
    points: tuple[np.ndarray, UnitCube] | None = None,
    solid: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> tuple[np.ndarray, Skeleton, UnitCube]:
    """In the paper's frame, where the selector was trained: `count` surface points with normals
    `(N,6)` and the mesh's curve skeleton; and the unit cube that maps a skeleton back to the mesh.
    `points` is the mesh's `prepare_points` of `count` points, and `solid` its `solid_voxels` for
    the curve skeleton, where they are made already."""
    cloud, cube = prepare_points(mesh.vertices, mesh.faces, count=count, seed=seed) if points is None else points
    curve = geometric_skeleton(mesh.vertices, mesh.faces, solid=solid)
    return to_paper_frame(cloud), Skeleton(to_paper_frame(cube.apply(curve.joints)), curve.parents, curve.names), cube
