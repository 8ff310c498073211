"""`rig-data build --out DIR ...` makes a training set; `rig-data stats DIR` describes one."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table

from rigcli.cli.common import run
from rigcli.data.build import REPORT, build_dataset
from rigcli.data.stats import dataset_stats, histogram, histogram_png

FOLDER = click.Path(exists=True, file_okay=False, path_type=Path)


@click.group(name="rig-data")
def command() -> None:
    """Build and inspect training sets in the Articulation-XL2.0 NPZ layout."""


@command.command()
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Empty folder to write shard_NNNNN.npz and build_report.json into.")
@click.option("--synth", default=0, show_default=True, type=click.IntRange(0), help="Procedural models to add.")
@click.option("--seed", default=0, show_default=True, type=int,
              help="Seed of the first procedural model (then seed+1, ...) and of the poses.")
@click.option("--from", "folders", multiple=True, type=FOLDER,
              help="Folder of OBJ + _rig.txt pairs, skinned GLB/glTF files or NPZ shards (repeatable).")
@click.option("--poses", default=0, show_default=True, type=click.IntRange(0),
              help="Pose-augmented copies of each artist rig.")
@click.option("--shard-size", default=500, show_default=True, type=click.IntRange(1), help="Samples per shard.")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1), help="Worker processes.")
@click.option("--licenses", help="Keep only the --from rigs whose MANIFEST.tsv licence is of these families, "
                                 "e.g. CC0,MIT,CC-BY (CC-BY-SA is a family of its own) [default: every rig].")
def build(out: Path, synth: int, seed: int, folders: tuple[Path, ...], poses: int, shard_size: int,
          workers: int, licenses: str | None) -> None:
    """Curate rigs, sample their point clouds and write them as training shards."""
    if not synth and not folders:
        raise click.UsageError("give --synth N and/or --from FOLDER")
    families = None if licenses is None else frozenset(f.strip().upper() for f in licenses.split(",") if f.strip())
    if families is not None and not families:
        raise click.UsageError("--licenses needs at least one licence family, e.g. CC0,MIT")
    report = build_dataset(out, list(folders), synth, seed, poses, shard_size, workers, families)
    console = Console()
    console.print(
        f"wrote {report['samples']} samples ({report['rigs_kept']} rigs + {report['posed_samples']} posed) "
        f"in {report['shards']} shards to {out} in {report['seconds']:.0f} s"
    )
    for reason, count in report["dropped"].items():
        console.print(f"  dropped {count}: {reason}")
    if report["renormalized"]:
        console.print(f"  renormalized weights of {len(report['renormalized'])} rigs")
    if report["failed"]:
        console.print(f"  failed {len(report['failed'])}, e.g. {next(iter(report['failed'].items()))}")
    if report["skipped"]:
        console.print(f"  skipped {len(report['skipped'])} files")
    console.print(f"details: {out / REPORT}")


@command.command()
@click.argument("folder", type=FOLDER)
@click.option("--histogram", "png", type=click.Path(dir_okay=False, path_type=Path),
              help="Also save the bone-count histogram as this PNG.")
def stats(folder: Path, png: Path | None) -> None:
    """Category mix, joint and bone counts, and mesh sizes of the shards in FOLDER."""
    counts = dataset_stats(folder)
    total = len(counts.joints)
    console = Console()
    categories = Table("category", "samples", "share", box=box.SIMPLE_HEAD, title=f"{total} samples")
    for name, count in counts.categories.most_common():
        categories.add_row(name, str(count), f"{100 * count / total:.1f}%")
    console.print(categories)
    for label, values in (("bones", counts.bones), ("joints", counts.joints)):
        console.print(histogram_table(label, histogram(values)))
    sizes = Table("", "min", "median", "mean", "max", box=box.SIMPLE_HEAD)
    for label, values in (("vertices", counts.vertices), ("joints", counts.joints)):
        sizes.add_row(label, *(f"{f(values):,.0f}" for f in (np.min, np.median, np.mean, np.max)))
    console.print(sizes)
    if png is not None:
        histogram_png(histogram(counts.bones), png)
        console.print(f"bone histogram: {png}")


def histogram_table(label: str, bins: list[tuple[int, int, int]]) -> Table:
    table = Table(label, "samples", "", box=box.SIMPLE_HEAD)
    top = max(count for _, _, count in bins) or 1
    for first, last, count in bins:
        table.add_row(f"{first}-{last}", str(count), "#" * round(30 * count / top))
    return table


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
