"""`rig INPUT -o OUT.glb`: rig one model."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import click

from rigcli.cli.common import EXIT_UNAVAILABLE, run
from rigcli.errors import RigcliError
from rigcli.export.glb import write_glb
from rigcli.io.atomic import check_writable
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet, write_rignet
from rigcli.pipeline import SkeletonModelMissing, make_skeleton, rig_mesh
from rigcli.skeleton.tokens import ORDERINGS

log = logging.getLogger("rigcli")

OUTPUT_SUFFIXES = (".glb", ".gltf", "_rig.txt")


@click.command(name="rig")
@click.argument("input_path", metavar="INPUT", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", type=click.Path(path_type=Path),
              help="Rigged file to write: .glb, .gltf or _rig.txt (RigNet text).")
@click.option("--skeleton", type=click.Path(path_type=Path),
              help="Use this skeleton (RigNet _rig.txt, in the mesh's frame) instead of generating one.")
@click.option("--skeleton-only", type=click.Path(path_type=Path),
              help="Only generate the skeleton and write it to this _rig.txt (no skinning).")
@click.option("--ordering", type=click.Choice(ORDERINGS), default="spatial", show_default=True,
              help="Skeleton model: spatial, or hier (root-first hierarchy).")
@click.option("--seed", default=0, show_default=True, help="Seed for point sampling and resampling.")
@click.option("--max-influences", default=4, show_default=True, type=click.IntRange(1, 8),
              help="Joints per vertex in the written file (top-k, renormalized).")
def command(input_path: Path, output: Path | None, skeleton: Path | None, skeleton_only: Path | None,
            ordering: str, seed: int, max_influences: int) -> int:
    """Make INPUT (OBJ, PLY, STL, OFF, GLB, GLTF, FBX) articulation-ready."""
    if output is None and skeleton_only is None:
        raise click.UsageError("give an output with -o OUT (or --skeleton-only OUT_rig.txt)")
    if output is not None and not output.name.endswith(OUTPUT_SUFFIXES):
        raise RigcliError(f"output {output} must end in one of {', '.join(OUTPUT_SUFFIXES)}")
    if skeleton_only is not None and not skeleton_only.name.endswith("_rig.txt"):
        raise RigcliError(f"--skeleton-only {skeleton_only} must end in _rig.txt")
    for path in (output, skeleton_only):
        if path is not None:
            check_writable(path)
    start = time.perf_counter()
    mesh = load_mesh(input_path)
    given = read_rignet(skeleton)[0] if skeleton is not None else None
    try:
        if skeleton_only is not None:
            write_rignet(skeleton_only, given or make_skeleton(mesh, ordering, seed))
            log.info("wrote %s", skeleton_only)
        if output is None:
            return 0
        rig = rig_mesh(mesh, given, ordering, seed)
    except SkeletonModelMissing as error:
        click.echo(f"rig: {error}", err=True)
        return EXIT_UNAVAILABLE
    if output.name.endswith("_rig.txt"):
        write_rignet(output, rig.skeleton, rig.weights)
    else:
        write_glb(output, rig, max_influences=max_influences)
    log.info(
        "wrote %s: %d joints, %d vertices in %.1f s",
        output, len(rig.skeleton), len(mesh.vertices), time.perf_counter() - start,
    )
    return 0


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
