"""The shipped models: where their checkpoint files are, and reading a checkpoint back, with torch
for training or as numpy arrays for `rig` (importing torch takes longer than the rest of a rig).

In a checkout they are the files of the top-level `weights/` folder. `pip install .` copies that
folder to `<prefix>/share/rigcli/weights` (setup.cfg `data_files`), where `sys.prefix` is the
environment's prefix, or the user base for `pip install --user`.
"""

from __future__ import annotations

import collections
import os
import pickle
import site
import sys
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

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


def root_path() -> Path:
    return models_folder() / "root.pt"


def landmarks_path() -> Path:
    return models_folder() / "landmarks.pt"


def up_path() -> Path:
    return models_folder() / "up.pt"


def refiner_path() -> Path:
    return models_folder() / "refiner.pt"


def read_checkpoint(path: str | os.PathLike, kind: str) -> tuple[dict, dict]:
    """A checkpoint's model weights as torch tensors, to train on, and the model config it was
    trained with (see `model_of`)."""
    import torch  # on use: only training reads checkpoints with torch

    return model_of(torch.load(path, map_location="cpu", weights_only=True), path, kind)


def read_arrays(path: str | os.PathLike, kind: str) -> tuple[dict[str, np.ndarray], dict]:
    """As `read_checkpoint`, without torch: the weights as numpy arrays, read from the zip archive
    `torch.save` writes (a pickle whose tensors point into raw little-endian storages beside it)."""
    try:
        with zipfile.ZipFile(path) as archive:
            pickled = next(name for name in archive.namelist() if name.endswith("/data.pkl"))
            state = TensorUnpickler(archive, pickled[: -len("data.pkl")]).load()
    except (OSError, zipfile.BadZipFile, StopIteration, pickle.UnpicklingError) as error:
        raise RigcliError(f"cannot read model {path}: {error}") from error
    weights, config = model_of(state, path, kind)
    return dict(weights), config


def model_of(state: dict, path: str | os.PathLike, kind: str) -> tuple[dict, dict]:
    """A checkpoint's weights and its model config less its `kind`, which must be `kind` (a skinning
    file given for a skeleton model is the user's to fix)."""
    config = dict(state["model_config"])
    found = config.pop("kind")
    if found != kind:
        raise RigcliError(f"{path} is a {found} checkpoint, not a {kind} one")
    return state["model"], config


def under(weights: dict, prefix: str) -> dict:
    """The weights named `prefix...`, without the prefix."""
    return {name[len(prefix):]: array for name, array in weights.items() if name.startswith(prefix)}


def with_surface(model: dict, config: dict, surface: tuple[dict, dict]) -> tuple[dict, dict]:
    """A checkpoint's weights `model` and `config` with the surface stage's `surface` (weights and
    config, as `read_checkpoint` gives them) after it: its weights under `surface.`, its config as
    the config's "surface", where the root and landmark finders' loaders look."""
    weights, surface_config = surface
    return {**model, **{f"surface.{name}": tensor for name, tensor in weights.items()}}, {**config, "surface": surface_config}

# The storages a checkpoint's tensors may use, as numpy types.
STORAGES = {"FloatStorage": np.float32, "DoubleStorage": np.float64, "LongStorage": np.int64,
            "IntStorage": np.int32, "BoolStorage": np.bool_}


class TensorUnpickler(pickle.Unpickler):
    """Unpickles a checkpoint's `data.pkl`, building each tensor as a numpy array from its storage;
    it knows nothing else of torch, so a pickle that asks for more is refused."""

    def __init__(self, archive: zipfile.ZipFile, folder: str) -> None:
        super().__init__(archive.open(folder + "data.pkl"))
        self.archive, self.folder = archive, folder

    def find_class(self, module: str, name: str):
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return rebuild_tensor
        if module == "torch" and name in STORAGES:
            return STORAGES[name]
        raise pickle.UnpicklingError(f"a model file holds {module}.{name}, which rigcli does not read")

    def persistent_load(self, key: tuple) -> np.ndarray:
        _, dtype, storage, _, _ = key  # ("storage", type, key, location, element count)
        return np.frombuffer(self.archive.read(f"{self.folder}data/{storage}"), np.dtype(dtype).newbyteorder("<"))


def rebuild_tensor(storage: np.ndarray, offset: int, size: tuple, stride: tuple, *_) -> np.ndarray:
    """A tensor's elements from its storage: `size` and `stride` count elements from `offset`."""
    strides = tuple(step * storage.itemsize for step in stride)
    return np.lib.stride_tricks.as_strided(storage[offset:], size, strides).astype(storage.dtype.newbyteorder("="))

