"""The shipped models: where their checkpoint files are, and reading a checkpoint back.

In a checkout they are the files of the top-level `weights/` folder. `pip install .` copies that
folder to `<prefix>/share/rigcli/weights` (setup.cfg `data_files`), where `sys.prefix` is the
environment's prefix, or the user base for `pip install --user`.
"""

from __future__ import annotations

import os
import site
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from rigcli.errors import RigcliError

INSTALLED = Path("share") / "rigcli" / "weights"


@dataclass
class ModelConfig:
    """A model's sizes, saved beside its weights (`to_dict`), so it can be rebuilt from the file alone."""

    width: int = 128
    heads: int = 4
    points: int = 4096  # surface points the model reads, in training and at inference

    def to_dict(self) -> dict:
        return asdict(self)


def models_folder() -> Path:
    """The folder of the shipped models: the source tree's `weights/` when rigcli runs from one,
    else the first installed copy (the environment's, then the user's); the environment's when none is."""
    source = Path(__file__).resolve().parents[1] / "weights"
    if source.is_dir():
        return source
    installed = [Path(prefix) / INSTALLED for prefix in (sys.prefix, site.getuserbase())]
    return next((folder for folder in installed if folder.is_dir()), installed[0])


def selector_path() -> Path:
    """The shipped joint selector (the file may be missing, as each of these)."""
    return models_folder() / "selector.pt"


def up_path() -> Path:
    return models_folder() / "up.pt"


def read_checkpoint(path: str | os.PathLike, kind: str) -> tuple[dict, dict]:
    """A checkpoint's model weights and the model config it was trained with, less its `kind`,
    which must be `kind` (a skinning file given for a skeleton model is the user's to fix)."""
    import torch  # on use: rigging to a given skeleton with the prior's weights never loads torch

    state = torch.load(path, map_location="cpu", weights_only=True)
    config = dict(state["model_config"])
    found = config.pop("kind")
    if found != kind:
        raise RigcliError(f"{path} is a {found} checkpoint, not a {kind} one")
    return state["model"], config
