"""`rig INPUT -o OUT.glb [-o OUT.fbx ...]`: rig one model, write it in every format asked for."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import click

from rigcli.choices import NAMINGS, SUFFIXES
from rigcli.cli.common import EXIT_UNAVAILABLE, run
from rigcli.cli.options import rigger_options
from rigcli.errors import ModelMissing, RigcliError
from rigcli.io.atomic import check_not_input, check_writable
from rigcli.threads import use_one_thread

log = logging.getLogger("rigcli")


@click.command(name="rig")
@click.argument("input_path", metavar="INPUT", type=click.Path(path_type=Path))
@click.option("-o", "--output", "outputs", multiple=True, type=click.Path(path_type=Path),
              help=f"Rigged file to write: {', '.join(SUFFIXES)} (RigNet text); repeat for several.")
@click.option("--skeleton", type=click.Path(path_type=Path),
              help="Use this skeleton (RigNet _rig.txt, in the mesh's frame) instead of generating one.")
@click.option("--skeleton-only", type=click.Path(path_type=Path),
              help="Only generate the skeleton and write it to this _rig.txt (no skinning).")
@click.option("--seed", default=0, show_default=True, help="Seed for point sampling and resampling.")
@click.option("--max-influences", default=4, show_default=True, type=click.IntRange(1, 8),
              help="Joints per vertex in the written files (top-k, renormalized).")
@click.option("--demo-animation", is_flag=True,
              help="Add a two-second looping clip that bends every joint (.glb, .gltf and .fbx outputs).")
@click.option("--motion", "motion_path", type=click.Path(path_type=Path), metavar="CLIP.bvh",
              help="Play this BVH motion capture on the rig (a humanoid), its joints matched by name "
                   "(.glb, .gltf and .fbx outputs).")
@click.option("--names", "naming", type=click.Choice(NAMINGS), default="generic", show_default=True,
              help="Joint names: as they are, or Mixamo's humanoid names (mixamorig:Hips, ...) for retargeting.")
@click.option("--preview", type=click.Path(path_type=Path),
              help="Also render the rig, front and side, weights as colours, to this image (.png, .jpg).")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
@rigger_options
def command(input_path: Path, outputs: tuple[Path, ...], skeleton: Path | None, skeleton_only: Path | None,
            up: str | None, ordering: str, seed: int, generator: str, max_influences: int, demo_animation: bool, naming: str,
            template: str, preview: Path | None, motion_path: Path | None, quiet: bool) -> int:
    """Make INPUT (OBJ, PLY, STL, OFF, GLB, GLTF, FBX) articulation-ready."""
    # Imported here, not at the top, so that `rig --help` does not wait for numpy, trimesh and torch.
    from rigcli.cli.progress import stage_display
    from rigcli.export.formats import ANIMATED, check_output
    from rigcli.export.preview import image_format
    from rigcli.export.retarget import motion_roles
    from rigcli.io.bvh import read_bvh
    from rigcli.pipeline import Rigger

    if quiet:
        log.setLevel(logging.ERROR)
    if not outputs and skeleton_only is None and preview is None:
        raise click.UsageError("give an output with -o OUT (or --skeleton-only OUT_rig.txt, --preview OUT.png)")
    if skeleton_only is not None and not skeleton_only.name.endswith("_rig.txt"):
        raise RigcliError(f"--skeleton-only {skeleton_only} must end in _rig.txt")
    if preview is not None:
        image_format(preview)
    # Every output is checked before the work starts, so a mistake costs no time and leaves no file.
    for path in outputs:
        check_output(path)
    for path in (skeleton_only, preview):
        if path is not None:
            check_writable(path)
    for path in (*outputs, skeleton_only, preview):
        if path is not None:
            check_not_input(path, (input_path, skeleton))
    if skeleton is not None and template != "none":
        raise click.UsageError("--skeleton and --template both give the skeleton: choose one")
    if motion_path is not None and demo_animation:
        raise click.UsageError("--motion and --demo-animation both give the clip: choose one")
    motion = read_bvh(motion_path) if motion_path is not None else None
    if motion is not None:
        motion_roles(motion)  # a clip that is no humanoid's fails now, not after the rigging
    option = "--motion" if motion is not None else "--demo-animation" if demo_animation else None
    if option and not any(path.name.lower().endswith(ANIMATED) for path in outputs):
        log.warning("%s: only .glb, .gltf and .fbx outputs carry the clip", option)
    start = time.perf_counter()
    rigger = Rigger(ordering, seed, generator, naming, up, template=template)
    with stage_display(quiet):
        try:
            rig = rigger.rig_file(input_path, outputs, skeleton, motion, skeleton_only=skeleton_only, preview=preview,
                                  max_influences=max_influences, demo_animation=demo_animation)
        except ModelMissing as error:
            click.echo(f"rig: {error}", err=True)
            return EXIT_UNAVAILABLE
    # Logged once the outputs exist: `rig_file` renames them into place as it returns.
    if skeleton_only is not None:
        log.info("wrote %s", skeleton_only)
    if rig is not None:
        log.info(
            "wrote %s: %d joints, %d vertices in %.1f s",
            ", ".join(map(str, outputs + ((preview,) if preview else ()))),
            len(rig.skeleton), len(rig.mesh.vertices), time.perf_counter() - start,
        )
    return 0


def main() -> None:
    use_one_thread()
    run(command)


if __name__ == "__main__":
    main()
