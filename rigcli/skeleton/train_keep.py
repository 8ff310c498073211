"""Retraining the joint selector's last layer (`head.1`, select.py) on the frozen states of the rest.

The selector was trained to keep every curve joint near an artist's joint, so where the curve
skeleton puts several joints about one artist joint it keeps them all. Here each artist joint makes
at most one curve joint a target, the nearest by an assignment of artist joints to curve joints
(`one_to_one_targets`), and that joint's move is the way to it. The head trains on the cached
`RigExample`s (examples.py), and the trunk stays as it was, so the heads over its states (root.py)
still fit.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from rigcli.errors import RigcliError
from rigcli.eval.skeleton import chamfer
from rigcli.io.atomic import atomic_output
from rigcli.skeleton.examples import TURNS, RigExample, held_out_split, load_rig_examples
from rigcli.skeleton.select import Selector, SelectorConfig, keep_mask
from rigcli.skeleton.selector_net import pad
from rigcli.skeleton.train_selector import keep_and_move_loss
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")


def one_to_one_targets(joints: np.ndarray, artist: np.ndarray, reach: float) -> np.ndarray:
    """`(J,)` the artist joint of `artist` `(K,3)` each curve joint of `joints` `(J,3)` is the target
    for, -1 for none: the pairs within `reach` of one assignment that makes the most such pairs,
    and of those the nearest."""
    distances = cdist(joints, artist)
    # Beyond reach costs more than any pair within it, so the assignment makes as many near pairs as it can.
    rows, columns = linear_sum_assignment(np.where(distances < reach, distances, reach * (len(joints) + len(artist))))
    near = distances[rows, columns] < reach
    targets = np.full(len(joints), -1)
    targets[rows[near]] = columns[near]
    return targets


class KeepHead(nn.Module):
    """The selector's `head.1` alone: each joint's keep logit `(B,J)` and move `(B,J,3)` from its
    state `(B,J,width)` (after `head.0`, as `Selector.hidden` gives it)."""

    def __init__(self, width: int, reach: float) -> None:
        super().__init__()
        self.reach = reach
        self.linear = nn.Linear(width, 4)

    def forward(self, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.linear(hidden)
        return out[..., 0], self.reach * torch.tanh(out[..., 1:])


def make_batch(examples: list[RigExample], targets: list[np.ndarray]):
    """A function drawing `(hidden, ways, targets, mask)` batches, each rig at one of its turns;
    `targets` are the examples' `one_to_one_targets` (the same at every turn)."""

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        chosen = torch.randint(len(examples), (size,), generator=generator).tolist()
        turns = torch.randint(TURNS, (size,), generator=generator).tolist()
        picked = [(examples[i], targets[i], t) for i, t in zip(chosen, turns)]
        hidden, ways, marked, mask = pad([[e.hidden[t] for e, _, t in picked],
                                          [(e.artist[t, k] - e.joints[t]) * (k >= 0)[:, None] for e, k, t in picked],
                                          [(k >= 0)[:, None] for _, k, _ in picked]])
        return hidden, ways, marked[..., 0].bool() & mask, mask

    return batch


def keep_loss(model: KeepHead, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    hidden, ways, targets, mask = inputs
    return keep_and_move_loss(*model(hidden), ways, targets, mask, model.reach)


def kept_scores(model: KeepHead, examples: list[RigExample], config: SelectorConfig) -> tuple[float, float]:
    """The mean count of curve joints kept, unturned, at the `config`'s threshold and spacing (before
    pruning keeps the root too) and their mean CD-J2J x100 to the artist's joints, moved."""
    counts, distances = [], []
    device = next(model.parameters()).device
    with torch.no_grad():
        for example in examples:
            logits, moves = (t.cpu().numpy() for t in model(torch.as_tensor(example.hidden[0], device=device)))
            moved = example.joints[0] + moves
            keep = keep_mask(1 / (1 + np.exp(-logits)), moved, config.threshold, config.spacing)
            counts.append(keep.sum())
            distances.append(100 * chamfer(moved[keep], example.artist[0]))
    return float(np.mean(counts)), float(np.mean(distances))


def validation(examples: list[RigExample], targets: list[np.ndarray], config: SelectorConfig):
    batch = make_batch(examples, targets)

    def validate(model: KeepHead) -> dict[str, float]:
        device = next(model.parameters()).device
        with torch.no_grad():
            loss = np.mean([keep_loss(model, [t.to(device) for t in batch(torch.Generator().manual_seed(i), 32)]).item()
                            for i in range(8)])
        kept, cd_j2j = kept_scores(model, examples, config)
        return {"loss": float(loss), "kept": kept, "cd_j2j": cd_j2j}

    return validate


def train_keep(folder: Path, selector: Selector, out: Path, config: TrainConfig, device: str = "cpu",
               validation_percent: int = 20, exclude: tuple[str, ...] = (), init: Path | None = None) -> Path:
    """Train a new `head.1` for `selector`, from its own (or `init`'s), on the rigs of `folder` but those
    whose name starts with an `exclude` prefix and the `validation_percent` held out as the selector's
    were; returns the last checkpoint (`with_keep_head` writes it into a copy of the selector)."""
    out.mkdir(parents=True, exist_ok=True)
    training, held_out = held_out_split(load_rig_examples(selector, folder, exclude, out / "examples.pt"), validation_percent)
    reach = selector.config.reach
    targets = lambda examples: [one_to_one_targets(e.joints[0], e.artist[0], reach) for e in examples]
    if not training:
        raise RigcliError(f"no usable artist rigs under {folder}")
    log.info("%d rigs to train on, %d held out", len(training), len(held_out))
    torch.manual_seed(config.seed)
    model = KeepHead(selector.config.width, reach)
    model.linear.load_state_dict({"weight": torch.as_tensor(selector.weights["head.1.weight"]),
                                  "bias": torch.as_tensor(selector.weights["head.1.bias"])})
    return train(model, {"kind": "keep", "width": selector.config.width, "reach": reach},
                 make_batch(training, targets(training)), validation(held_out, targets(held_out), selector.config),
                 config, out, device, objective=keep_loss, init=init)


def with_keep_head(selector: Path, head: Path, output: Path) -> None:
    """Write `selector`'s checkpoint to `output` with the `head.1` of the keep head checkpoint `head`."""
    state = torch.load(selector, map_location="cpu", weights_only=True)
    trained = torch.load(head, map_location="cpu", weights_only=True)
    model = dict(state["model"], **{"head.1.weight": trained["model"]["linear.weight"],
                                    "head.1.bias": trained["model"]["linear.bias"]})
    with atomic_output(output) as temporary:
        torch.save({"model": model, "model_config": state["model_config"], "step": state["step"]}, temporary)
