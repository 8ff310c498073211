"""Time and peak memory of skinning at 5k, 20k and 100k vertices, next to Blender's bone heat.

    python benchmarks/skinning.py [--bpy-python PYTHON] [--bone-heat-scale 1]

One procedural humanoid (rigcli.data.synth) and its skeleton, 2 units across (a person in metres),
subdivided and decimated to each vertex count. Each measurement runs in a fresh process and gives
seconds and the peak resident memory the call adds (peak_memory.py): rigcli's bone heat prior and, where
one is shipped, its refinement (rigcli.skinning.refine, the default), each after a warm-up call on a
small mesh, and Blender's bone heat on the same mesh and skeleton (bone_heat.py; Blender's parenting alone, not building the scene).
Ratios are to the prior.
"""

from __future__ import annotations

import argparse
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

import numpy as np
from rich.console import Console
from rich.table import Table

from bone_heat_runner import add_bone_heat_options, bone_heat, bpy_python
from peak_memory import measured
from preprocess import with_face_count
from rigcli.data.synth.generate import generate
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh, Skeleton
from rigcli.skinning.heat import skinning_prior
from rigcli.skinning.refine import shipped_refiner

VERTEX_COUNTS = (5_000, 20_000, 100_000)
WARM_UP = 1_000  # vertices of the mesh that pays for lazy initialization (scipy, open3d) before timing
T = TypeVar("T")

SEED = 0  # of the humanoid: 60 joints
SIZE = 2.0  # the humanoid's largest extent: a person in metres, Blender's unit (bone heat depends on it)


def humanoid(vertex_count: int) -> tuple[Mesh, Skeleton]:
    """The procedural humanoid, SIZE across, with about `vertex_count` vertices (a closed surface has
    twice as many faces)."""
    rig = generate(SEED, "humanoid").rig
    cube = UnitCube.fit(rig.mesh.vertices)
    vertices, faces = with_face_count(rig.mesh.to_trimesh(), 2 * vertex_count)
    skeleton = cube.apply_skeleton(rig.skeleton).transformed(SIZE, np.zeros(3))
    return Mesh.from_arrays(SIZE * cube.apply(vertices), faces), skeleton


def cost(mesh: Mesh, skeleton: Skeleton, refined: bool) -> tuple[float, float]:
    """Seconds and peak MiB of the prior's weights, or the shipped refiner's; run it in a fresh process
    (see peak_memory.py)."""
    method = shipped_refiner() if refined else skinning_prior
    weights = lambda mesh, skeleton: method(mesh.vertices, mesh.faces, skeleton)
    weights(*humanoid(WARM_UP))
    _, seconds, mib = measured(weights, mesh, skeleton)
    return seconds, mib


def in_fresh_process(function: Callable[..., T], *args) -> T:
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(function, *args).result()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bone_heat_options(parser)
    args = parser.parse_args()
    python = bpy_python(args.bpy_python)

    meshes = [humanoid(count) for count in VERTEX_COUNTS]
    table = Table(title=f"skinning cost, procedural humanoid, {len(meshes[0][1])} joints"
                        + ("" if python is None else f"; bone heat at scale {args.bone_heat_scale:g}"))
    refined = shipped_refiner() is not None
    for column in ("V", "F", "prior s", "MiB", "refined s", "MiB", "bone heat s", "MiB", "x prior",
                   "unweighted"):
        table.add_column(column, justify="right")
    for mesh, skeleton in meshes:
        seconds, mib = in_fresh_process(cost, mesh, skeleton, False)
        row = [str(len(mesh.vertices)), str(len(mesh.faces)), f"{seconds:.2f}", f"{mib:.0f}"]
        row += [f"{value:.{digits}f}" for value, digits in zip(in_fresh_process(cost, mesh, skeleton, True), (2, 0))] if refined else ["", ""]
        if python is None:
            row += ["", "", "", ""]
        else:
            heat = bone_heat(mesh.vertices, mesh.faces, skeleton, python, args.bone_heat_scale)
            row += [f"{heat.seconds:.2f}", f"{heat.mib:.0f}", f"{heat.seconds / seconds:.1f}", str(heat.unweighted)]
        table.add_row(*row)
    Console(width=140).print(table)
    print("MiB: peak resident memory the call adds, each call in a fresh process; x prior: seconds over the prior's")


if __name__ == "__main__":
    main()
