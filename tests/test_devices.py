"""The trainers' validations keep every tensor on their model's device.

There is no GPU here, so `Elsewhere` plays one on the CPU: the model's tensors, and whatever is
moved to or made on its device, are tagged, and an operation mixing tagged and untagged tensors
fails as mixing a GPU's and the CPU's does.
"""

from __future__ import annotations


import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_flatten, tree_map_only

from rigcli.rig import Skeleton
from rigcli.skeleton import train_selector
from rigcli.skeleton.select import SelectorConfig
from rigcli.skeleton.selector_net import JointSelector

# The device the model reports: tensors said to go there stay on the CPU, tagged.
ELSEWHERE = torch.device("meta")


class Elsewhere(TorchFunctionMode):
    """Runs torch as if `model` were on a second device (see the module's docstring). As on a GPU,
    0-dim CPU tensors mix freely, CPU indices may index the device's tensors, copies cross over,
    and `.numpy()` of a device tensor fails."""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        for tensor in [*model.parameters(), *model.buffers()]:
            tensor.elsewhere = True

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = dict(kwargs or {})
        tensors = [t for t in tree_flatten((args, kwargs))[0] if isinstance(t, torch.Tensor)]
        tagged = [on_device(t) for t in tensors]
        if getattr(func, "__self__", None) is torch.Tensor.device:
            return ELSEWHERE if tagged[0] else func(*args, **kwargs)
        name = getattr(func, "__name__", "")
        if name in ("numpy", "__array__") and tagged[0]:
            raise TypeError("can't convert a device tensor to numpy: copy it to the CPU first")
        target, args, kwargs = moved_to(name, args, kwargs)
        if target is not None:  # `.to`, `.cpu` and factories given a device
            generator = kwargs.get("generator")
            if target == ELSEWHERE and generator is not None and generator.device.type == "cpu":
                raise RuntimeError("a CPU generator cannot draw on the device")
            # A copy, as a move between devices makes: the tensor moved from keeps its own device.
            return tag(tree_map_only(torch.Tensor, torch.clone, func(*args, **kwargs)), target == ELSEWHERE)
        if name == "__getitem__":
            if not tagged[0] and any(tagged[1:]):
                raise RuntimeError("a CPU tensor indexed by the device's indices")
            return tag(func(*args, **kwargs), tagged[0])
        if name not in ("__setitem__", "copy_"):
            mixed = [t for t, on in zip(tensors, tagged) if not on and t.dim() > 0]
            if any(tagged) and mixed:
                raise RuntimeError(f"{name}: expected all tensors on one device, found the model's and "
                                   f"the CPU's {tuple(mixed[0].shape)}")
            if any(tagged) and kwargs.get("generator") is not None:
                raise RuntimeError(f"{name}: a CPU generator cannot draw on the device")
        return tag(func(*args, **kwargs), any(tagged))


def on_device(tensor: torch.Tensor) -> bool:
    return getattr(tensor, "elsewhere", False)


def moved_to(name: str, args: tuple, kwargs: dict) -> tuple[torch.device | None, tuple, dict]:
    """Where `.to`, `.cpu` or a factory's `device=` puts its result (None: not a move), and the
    call's arguments with that device made the CPU."""
    cpu = torch.device("cpu")
    if name == "cpu":
        return cpu, args, kwargs
    if kwargs.get("device") is not None:
        return torch.device(kwargs["device"]), args, {**kwargs, "device": cpu}
    if name == "to":
        for index, arg in enumerate(args[1:], 1):
            if isinstance(arg, (str, torch.device)):
                return torch.device(arg), (*args[:index], cpu, *args[index + 1:]), kwargs
            if isinstance(arg, torch.Tensor):
                return (ELSEWHERE if on_device(arg) else cpu), args, kwargs
    return None, args, kwargs


def tag(result, elsewhere: bool):
    for tensor in tree_flatten(result)[0]:
        if isinstance(tensor, torch.Tensor):
            tensor.elsewhere = elsewhere
    return result


TINY_SELECTOR = SelectorConfig(width=16, heads=2, layers=1)

def test_a_tensor_left_on_the_cpu_fails_and_one_moved_to_the_models_device_runs() -> None:
    model = torch.nn.Linear(3, 2)
    with Elsewhere(model), torch.no_grad():
        device = next(model.parameters()).device
        assert device == ELSEWHERE
        assert model(torch.zeros(4, 3, device=device)).shape == (4, 2)
        assert model(torch.zeros(4, 3).to(device)).shape == (4, 2)
        with pytest.raises(RuntimeError, match="one device"):
            model(torch.zeros(4, 3))
        with pytest.raises(TypeError, match="numpy"):
            model(torch.zeros(4, 3, device=device)).numpy()
        assert model(torch.zeros(4, 3, device=device)).cpu().numpy().shape == (4, 2)


def test_selector_validation_keeps_its_tensors_on_the_models_device() -> None:
    joints = np.array([[0, 0, -0.3], [0, 0, 0], [0, 0, 0.3], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
    curve = Skeleton(joints, np.array([-1, 0, 1, 1, 3, 4]), tuple("abcdef"))
    cloud = np.concatenate([np.column_stack([joints + [0, 0.05, 0], np.tile([0, 1, 0], (6, 1))])] * 32)
    features = train_selector.joint_features(curve, cloud)
    example = train_selector.CurveExample(curve, cloud[:, :3].mean(axis=0), train_selector.joint_patches(joints, cloud),
                                          features, np.zeros((6, 3)), joints[[0, 2, 5]], "arm")
    torch.manual_seed(0)
    model = JointSelector(TINY_SELECTOR).eval()
    validate = train_selector.validation([example])
    with Elsewhere(model):
        scores = validate(model)
    assert np.isfinite(scores["loss"]) and np.isfinite(scores["cd_j2j"])
