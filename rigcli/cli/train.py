"""`rig-train skeleton|selector|skin --data DIR`: train a model on dataset shards; `rig-train export` ships one.

Runs on one process by default; `torchrun --nproc_per_node N -m rigcli.cli.train skeleton ...`
trains with DistributedDataParallel on N GPUs or processes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import click
import torch

from rigcli.cli.common import run
from rigcli.io.atomic import atomic_output
from rigcli.models import read_checkpoint
from rigcli.preprocess.up_scorer import UpScorerConfig
from rigcli.skeleton.model import SkeletonModelConfig
from rigcli.skeleton.select import SelectorConfig
from rigcli.choices import ORDERINGS
from rigcli.skinning.model import SkinningModelConfig
from rigcli.skinning.train import QUERIES
from rigcli.training import TrainConfig

FOLDER = click.Path(exists=True, file_okay=False, path_type=Path)


def training_options(batch_size: int) -> Callable[[Callable], Callable]:
    """The options every trainer takes: data, device, the `TrainConfig` schedule, exclusions, seed."""
    options = [
        click.option("--data", required=True, type=FOLDER, help="Folder of dataset shards (rig-data build)."),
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
                     help="Leave out samples whose id starts with this (e.g. mt_ for Minetest's pivot-star rigs)."),
        click.option("--seed", default=0, show_default=True),
        click.option("--init", type=click.Path(exists=True, dir_okay=False, path_type=Path),
                     help="Start from this checkpoint's weights and sizes (fresh optimizer and schedule)."),
    ]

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
@training_options(batch_size=TrainConfig.batch_size)
@click.option("--out", type=click.Path(path_type=Path), help="Run folder: checkpoints and train.log.")
@click.option("--ordering", type=click.Choice(ORDERINGS), default="spatial", show_default=True)
@click.option("--width", default=SkeletonModelConfig.width, show_default=True)
@click.option("--heads", default=SkeletonModelConfig.heads, show_default=True)
@click.option("--decoder-layers", default=SkeletonModelConfig.decoder_layers, show_default=True)
@click.option("--encoder-layers", default=SkeletonModelConfig.encoder_layers, show_default=True)
@click.option("--shape-tokens", default=SkeletonModelConfig.shape_tokens, show_default=True)
@click.option("--points", default=SkeletonModelConfig.points, show_default=True,
              help="Surface points the encoder reads (in training and at inference).")
@click.option("--grounded", is_flag=True,
              help="Anchor shape tokens at surface points and embed bins by their coordinate "
                   "(added to an --init model that lacks them).")
@click.option("--prior-bones", type=click.IntRange(min=0),
              help="Guide the model with this many bones of the curve skeleton beside the points "
                   "(added to an --init model that lacks them) [default: 0, or the --init model's].")
def skeleton(data: Path, out: Path | None, ordering: str, device: str, points: int, width: int, heads: int,
             decoder_layers: int, encoder_layers: int, shape_tokens: int, exclude_prefix: tuple[str, ...],
             init: Path | None, grounded: bool, prior_bones: int | None,
             **train_options) -> None:
    """Train the skeleton transformer; resumes when the run folder has a checkpoint."""
    from rigcli.skeleton.train import train_skeleton  # torch-heavy imports only when training

    if init is not None:
        sizes = read_checkpoint(init, "skeleton")[1]
        sizes.pop("ordering")
        # The flags add grounding or guidance to the --init model's sizes; unset, they keep its own.
        if grounded:
            sizes["grounded"] = True
        if prior_bones is not None:
            sizes["prior_bones"] = prior_bones
        model_config = SkeletonModelConfig(**sizes)
    else:
        model_config = SkeletonModelConfig(width=width, heads=heads, shape_tokens=shape_tokens, points=points,
                                           encoder_layers=encoder_layers, decoder_layers=decoder_layers,
                                           grounded=grounded, prior_bones=prior_bones or 0)
    out = out or Path("runs") / f"skeleton_{ordering}"
    train_skeleton(data, out, ordering, model_config, TrainConfig(**train_options), device,
                   exclude=exclude_prefix, init=init)


@command.command()
@training_options(batch_size=8)
@run_folder("runs/skinning", "the cached priors")
@click.option("--width", default=SkinningModelConfig.width, show_default=True)
@click.option("--max-joints", default=SkinningModelConfig.max_joints, show_default=True)
@click.option("--points", default=SkinningModelConfig.points, show_default=True,
              help="Context points carrying the noised weights (in training and at inference).")
@click.option("--queries", default=QUERIES, show_default=True,
              help="Points per sample where the clean weights are supervised.")
@click.option("--max-samples", type=int, help="Use only the first N usable samples, in shard order.")
@click.option("--workers", default=2, show_default=True, help="Processes computing the geodesic priors.")
def skin(data: Path, out: Path, device: str, width: int, max_joints: int, points: int, queries: int,
         max_samples: int | None, exclude_prefix: tuple[str, ...], workers: int, init: Path | None,
         **train_options) -> None:
    """Train the skinning denoiser on ground-truth skeletons and weights; resumes like `skeleton`."""
    from rigcli.skinning.train import train_skinning

    if init is not None:
        sizes = read_checkpoint(init, "skinning")[1]
        sizes.pop("schedule", None)  # the trainer saves the schedule it trains on
        model_config = SkinningModelConfig(**sizes)
    else:
        model_config = SkinningModelConfig(width=width, max_joints=max_joints, points=points)
    train_skinning(data, out, model_config, TrainConfig(**train_options), device, exclude=exclude_prefix,
                   max_samples=max_samples, queries=queries, workers=workers, init=init)


@command.command()
@training_options(batch_size=32)
@run_folder("runs/selector", "the cached curve skeletons")
@click.option("--validation-percent", default=20, show_default=True,
              help="Source models held out (with their posed copies) to validate on.")
@click.option("--width", default=SelectorConfig.width, show_default=True)
@click.option("--layers", default=SelectorConfig.layers, show_default=True)
def selector(data: Path, out: Path, device: str, width: int, layers: int, validation_percent: int,
             exclude_prefix: tuple[str, ...], init: Path | None, **train_options) -> None:
    """Train the joint selector (which curve joints artists keep, and where); resumes like `skeleton`."""
    from rigcli.skeleton.train_selector import train_selector

    if init is not None:
        model_config = SelectorConfig(**read_checkpoint(init, "selector")[1])
    else:
        model_config = SelectorConfig(width=width, layers=layers)
    train_selector(data, out, model_config, TrainConfig(**train_options), device,
                   validation_percent=validation_percent, exclude=exclude_prefix, init=init)


@command.command()
@training_options(batch_size=16)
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
@click.argument("checkpoint", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("output", type=click.Path(path_type=Path))
@click.option("--threshold", type=click.FloatRange(0, 1, min_open=True, max_open=True),
              help="A selector's keep threshold, chosen on held-out rigs after training.")
def export(checkpoint: Path, output: Path, threshold: float | None) -> None:
    """Write CHECKPOINT's model weights and config (no optimizer state) to OUTPUT for weights/."""
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    model_config = dict(state["model_config"])
    if threshold is not None:
        if model_config["kind"] != "selector":
            raise click.UsageError(f"--threshold is for a selector, and {checkpoint} is a {model_config['kind']} checkpoint")
        model_config["threshold"] = threshold
    with atomic_output(output) as temporary:
        torch.save({"model": state["model"], "model_config": model_config, "step": state["step"]}, temporary)


def main() -> None:
    run(command)


if __name__ == "__main__":
    main()
