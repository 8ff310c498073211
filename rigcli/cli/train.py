"""`rig-train selector|keep|root|landmarks|landmark-surface|up|refiner --data DIR`: train a model (the selector
on dataset shards, the others on folders of meshes and rigs); `rig-train export` ships one.

Runs on one process by default; `torchrun --nproc_per_node N -m rigcli.cli.train selector ...`
trains with DistributedDataParallel on N GPUs or processes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import click
import torch

from rigcli.cli.common import run
from rigcli.errors import RigcliError
from rigcli.io.atomic import atomic_output
from rigcli.models import read_checkpoint, selector_path, with_surface
from rigcli.preprocess.up_scorer import UpScorerConfig
from rigcli.skeleton.landmark_surface import SurfaceConfig
from rigcli.skeleton.landmarks import LandmarkConfig
from rigcli.skeleton.root import RootConfig, RootSurfaceConfig
from rigcli.skeleton.select import SelectorConfig
from rigcli.skinning.refine import RefinerConfig
from rigcli.training import TrainConfig

FOLDER = click.Path(exists=True, file_okay=False, path_type=Path)
# The kind of surface stage `export --surface` puts after each kind of model.
SURFACE_STAGES = {"root": "root_surface", "landmarks": "landmark_surface"}


# What each trainer's --data holds: only the selector trains on shards.
SHARDS = "Folder of dataset shards (rig-data build)."
ARTIST_RIGS = "Folder of artist rigs, NAME.obj + NAME_rig.txt (../shared/data/train)."
HUMANOIDS = "Folder of artist rigs, NAME.obj + NAME_rig.txt, with a MANIFEST.tsv that says which are humanoids."
UPRIGHT = "Folder of upright OBJs (../shared/data/train)."


def training_options(batch_size: int, data: str) -> Callable[[Callable], Callable]:
    """The options every trainer takes: data (`data` says what it holds), device, the `TrainConfig`
    schedule, exclusions, seed."""
    options = [
        click.option("--data", required=True, type=FOLDER, help=data),
        click.option("--device", default="cpu", show_default=True, help="cpu, cuda, cuda:1, ..."),
        click.option("--steps", default=TrainConfig.steps, show_default=True),
        click.option("--batch-size", default=batch_size, show_default=True),
        click.option("--lr", "learning_rate", default=TrainConfig.learning_rate, show_default=True),
        click.option("--warmup", "warmup_steps", default=TrainConfig.warmup_steps, show_default=True),
        click.option("--checkpoint-every", default=TrainConfig.checkpoint_every, show_default=True),
        click.option("--validate-every", default=TrainConfig.validate_every, show_default=True),
        click.option("--bf16/--no-bf16", default=None,
                     help="bfloat16 autocast [default: on where the device computes it natively]."),
        click.option("--exclude-prefix", multiple=True,
                     help="Leave out the samples or rigs whose name starts with this (e.g. mt_ for Minetest's pivot-star rigs)."),
        click.option("--seed", default=0, show_default=True),
        click.option("--init", type=click.Path(exists=True, dir_okay=False, path_type=Path),
                     help="Start from this checkpoint's weights and sizes (fresh optimizer and schedule)."),
    ]
    return stacked(options)


def stacked(options: list[Callable[[Callable], Callable]]) -> Callable[[Callable], Callable]:
    """One decorator that adds `options` to a command in the order listed (click shows them so)."""

    def decorate(command: Callable) -> Callable:
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


def run_folder(default: str, keeps: str) -> Callable[[Callable], Callable]:
    """The --out option of a trainer whose run folder also keeps `keeps`."""
    return click.option("--out", type=click.Path(path_type=Path), default=Path(default), show_default=True,
                        help=f"Run folder: checkpoints, train.log and {keeps}.")


@click.group(name="rig-train")
def command() -> None:
    """Train rigcli's models with rigcli's own training code."""


@command.command()
@training_options(batch_size=32, data=SHARDS)
@run_folder("runs/selector", "the cached curve skeletons")
@click.option("--validation-percent", default=20, show_default=True,
              help="Source models held out (with their posed copies) to validate on.")
@click.option("--width", default=SelectorConfig.width, show_default=True)
@click.option("--layers", default=SelectorConfig.layers, show_default=True)
def selector(data: Path, out: Path, device: str, width: int, layers: int, validation_percent: int,
             exclude_prefix: tuple[str, ...], init: Path | None, **train_options) -> None:
    """Train the joint selector (which curve joints artists keep, and where); resumes when the run folder has a checkpoint."""
    from rigcli.skeleton.train_selector import train_selector

    if init is not None:
        model_config = SelectorConfig(**read_checkpoint(init, "selector")[1])
    else:
        model_config = SelectorConfig(width=width, layers=layers)
    train_selector(data, out, model_config, TrainConfig(**train_options), device,
                   validation_percent=validation_percent, exclude=exclude_prefix, init=init)


def head_options(default_hidden: int) -> Callable[[Callable], Callable]:
    """The options of a trainer of a head over the joint selector's hidden states."""
    options = [
        click.option("--selector", type=click.Path(exists=True, dir_okay=False, path_type=Path),
                     help="The joint selector whose hidden states it reads [default: the shipped one]."),
        click.option("--validation-percent", default=20, show_default=True,
                     help="Rigs held out to validate on, as the selector's."),
        click.option("--hidden", default=default_hidden, show_default=True),
    ]
    return stacked(options)


def head_setup(config_class: type, kind: str, selector: Path | None, init: Path | None, hidden: int):
    """The joint selector a head reads (the shipped one unless `selector`) and the head's config:
    `init`'s, or a new one of `hidden` width tied to that selector."""
    from rigcli.skeleton.select import load_selector

    joint_selector = load_selector(selector or selector_path())
    if init is not None:
        return joint_selector, config_class(**read_checkpoint(init, kind)[1])
    return joint_selector, config_class(width=joint_selector.config.width, hidden=hidden, selector=joint_selector.digest())


@command.command()
@training_options(batch_size=32, data=ARTIST_RIGS)
@run_folder("runs/root", "the cached examples")
@head_options(RootConfig.hidden)
def root(data: Path, out: Path, device: str, selector: Path | None, hidden: int, validation_percent: int,
         exclude_prefix: tuple[str, ...], init: Path | None, **train_options) -> None:
    """Train the root finder on the artist rigs of a folder of OBJs with RigNet `_rig.txt` files (not shards)."""
    from rigcli.skeleton.train_root import train_root

    joint_selector, model_config = head_setup(RootConfig, "root", selector, init, hidden)
    train_root(data, joint_selector, out, model_config, TrainConfig(**train_options), device,
               validation_percent=validation_percent, exclude=exclude_prefix, init=init)


@command.command(name="root-surface")
@training_options(batch_size=32, data=ARTIST_RIGS)
@run_folder("runs/root_surface", "the cached examples, curve bones and clouds, and each fold's root finder")
@click.option("--root", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True,
              help="The root finder's checkpoint whose roots the stage moves.")
@click.option("--selector", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="The joint selector the root finder reads [default: the shipped one].")
@click.option("--validation-percent", default=20, show_default=True, help="Rigs held out to validate on, as the selector's.")
def root_surface(data: Path, out: Path, device: str, root: Path, selector: Path | None, validation_percent: int,
                 exclude_prefix: tuple[str, ...], init: Path | None, **train_options) -> None:
    """Train the root finder's surface stage on the artist rigs of a folder of OBJs with RigNet `_rig.txt` files."""
    from rigcli.skeleton.select import load_selector
    from rigcli.skeleton.train_root import train_root_surface

    model_config = RootSurfaceConfig(**read_checkpoint(init, "root_surface")[1]) if init is not None else RootSurfaceConfig()
    train_root_surface(data, load_selector(selector or selector_path()), root, out, model_config, TrainConfig(**train_options),
                       device, validation_percent=validation_percent, exclude=exclude_prefix, init=init)


@command.command()
@training_options(batch_size=32, data=HUMANOIDS)
@run_folder("runs/landmarks", "the cached examples and procedural humanoids")
@head_options(LandmarkConfig.hidden)
@click.option("--synth", default=0, show_default=True, help="Procedural humanoids added, and as many other procedural models.")
def landmarks(data: Path, out: Path, device: str, selector: Path | None, hidden: int, validation_percent: int,
              synth: int, exclude_prefix: tuple[str, ...], init: Path | None, **train_options) -> None:
    """Train the humanoid landmark finder (--template mixamo) on the artist rigs of a folder with a MANIFEST.tsv (not shards)."""
    from rigcli.skeleton.train_landmarks import train_landmarks

    joint_selector, model_config = head_setup(LandmarkConfig, "landmarks", selector, init, hidden)
    train_landmarks(data, joint_selector, out, model_config, TrainConfig(**train_options), device,
                    validation_percent=validation_percent, exclude=exclude_prefix, init=init, synth=synth)


@command.command(name="landmark-surface")
@training_options(batch_size=128, data=HUMANOIDS)
@run_folder("runs/landmark_surface", "the cached bodies (surface samples and landmarks)")
@click.option("--validation-percent", default=20, show_default=True, help="Artists' humanoids held out, as the selector's.")
@click.option("--synth", default=200, show_default=True, help="Procedural humanoids added.")
def landmark_surface(data: Path, out: Path, device: str, validation_percent: int, synth: int,
                     exclude_prefix: tuple[str, ...], init: Path | None, **train_options) -> None:
    """Train the landmark finder's surface stage on the humanoids of a folder with a MANIFEST.tsv (not shards)."""
    from rigcli.skeleton.train_landmark_surface import train_landmark_surface

    model_config = SurfaceConfig(**read_checkpoint(init, "landmark_surface")[1]) if init is not None else SurfaceConfig()
    train_landmark_surface(data, out, model_config, TrainConfig(**train_options), device,
                           validation_percent=validation_percent, exclude=exclude_prefix, init=init, synth=synth)


@command.command()
@training_options(batch_size=32, data=ARTIST_RIGS)
@run_folder("runs/keep", "the cached examples and the selector with the new head (selector.pt)")
@click.option("--selector", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="The joint selector whose last layer it retrains [default: the shipped one].")
@click.option("--validation-percent", default=20, show_default=True, help="Rigs held out to validate on, as the selector's.")
def keep(data: Path, out: Path, device: str, selector: Path | None, validation_percent: int,
         exclude_prefix: tuple[str, ...], init: Path | None, **train_options) -> None:
    """Retrain the joint selector's last layer, one curve joint per artist joint, on the artist rigs of a folder (not shards)."""
    from rigcli.skeleton.select import load_selector
    from rigcli.skeleton.train_keep import train_keep, with_keep_head

    checkpoint = selector or selector_path()
    head = train_keep(data, load_selector(checkpoint), out, TrainConfig(**train_options), device, validation_percent,
                      exclude_prefix, init)
    with_keep_head(checkpoint, head, out / "selector.pt")


@command.command()
@training_options(batch_size=16, data=UPRIGHT)
@run_folder("runs/up", "the cached surface samples")
@click.option("--synth", default=400, show_default=True, help="Procedural models added, placed upright.")
@click.option("--width", default=UpScorerConfig.width, show_default=True)
def up(data: Path, out: Path, device: str, synth: int, width: int, exclude_prefix: tuple[str, ...],
       init: Path | None, **train_options) -> None:
    """Train the up scorer on the upright meshes of a folder of OBJs (not shards) and procedural ones."""
    from rigcli.preprocess.train_up_scorer import train_up_scorer

    if init is not None:
        width = read_checkpoint(init, "up")[1]["width"]
    train_up_scorer(data, out, TrainConfig(**train_options), UpScorerConfig(width=width), synth, device,
                    init=init, exclude=exclude_prefix)


@command.command()
@training_options(batch_size=4096, data=ARTIST_RIGS)
@run_folder("runs/refiner", "the cached candidate features")
@click.option("--width", default=RefinerConfig.width, show_default=True)
def refiner(data: Path, out: Path, device: str, width: int, exclude_prefix: tuple[str, ...], init: Path | None,
            **train_options) -> None:
    """Train the bone heat refiner on a folder of artist rigs (NAME.obj + NAME_rig.txt, not shards)."""
    from rigcli.skinning.train_refiner import train_refiner

    if init is not None:
        width = read_checkpoint(init, "refiner")[1]["width"]
    train_refiner(data, out, RefinerConfig(width=width), TrainConfig(**train_options), exclude_prefix, device, init)


@command.command()
@click.argument("checkpoints", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("output", type=click.Path(path_type=Path))
@click.option("--threshold", type=click.FloatRange(0, 1, min_open=True, max_open=True),
              help="A selector's keep threshold, or the up scorer's confidence below which the file's up is "
                   "kept, chosen on held-out rigs after training.")
@click.option("--surface", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="A surface stage's checkpoint (a root finder's or the landmarks'), to follow the model in OUTPUT.")
def export(checkpoints: tuple[Path, ...], output: Path, threshold: float | None, surface: Path | None) -> None:
    """Write CHECKPOINTS' model weights and config (no optimizer state) to OUTPUT for weights/:
    one checkpoint's, or several landmark finders' as one that averages them (and `--surface`'s stage after them, or after a root finder)."""
    states = [torch.load(checkpoint, map_location="cpu", weights_only=False) for checkpoint in checkpoints]
    state = states[0]
    if len(states) > 1:
        from rigcli.skeleton.landmarks import ensemble

        state = ensemble(states)
    model_config = dict(state["model_config"])
    if threshold is not None:
        if model_config["kind"] not in ("selector", "up"):
            raise click.UsageError(f"--threshold is for a selector or an up scorer, and {checkpoints[0]} is a {model_config['kind']} checkpoint")
        model_config["threshold"] = threshold
    model = state["model"]
    if surface is not None:
        if model_config["kind"] not in SURFACE_STAGES:
            raise RigcliError(f"a surface stage follows a root or landmark finder, "
                              f"and {checkpoints[0]} is a {model_config['kind']} checkpoint")
        stage = read_checkpoint(surface, SURFACE_STAGES[model_config["kind"]])
        model, model_config = with_surface(model, model_config, stage)
    with atomic_output(output) as temporary:
        torch.save({"model": model, "model_config": model_config, "step": state["step"]}, temporary)


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
