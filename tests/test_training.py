"""The shared training loop: its schedule, its checkpoints, and an exact resume."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from rigcli.errors import RigcliError
from rigcli.models import read_checkpoint
from rigcli.training import TrainConfig, learning_rate, rank_device, train


class Regression(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.linear = torch.nn.Linear(4, 1)

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.mse_loss(self.linear(x), y)


def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    x = torch.randn(size, 4, generator=generator)
    return x, x @ torch.tensor([[1.0], [-2.0], [0.5], [3.0]]) + 0.1


CONFIG = TrainConfig(steps=100, batch_size=8, learning_rate=0.2, min_learning_rate=0.01, warmup_steps=5,
                     weight_decay=0.0, bf16=False, checkpoint_every=20, validate_every=50)


def test_schedule_warms_up_then_decays_to_the_floor() -> None:
    rates = [learning_rate(step, CONFIG) for step in range(CONFIG.steps)]
    assert rates[0] < rates[4] == CONFIG.learning_rate
    assert all(a >= b for a, b in zip(rates[5:], rates[6:]))
    assert abs(learning_rate(CONFIG.steps, CONFIG) - CONFIG.min_learning_rate) < 1e-12


def train_run(out: Path, draw=batch) -> Regression:
    torch.manual_seed(0)
    model = Regression()
    train(model, {"kind": "test"}, draw, lambda m: {"ok": 1.0}, CONFIG, out)
    return model


def test_killed_then_resumed_run_matches_an_uninterrupted_one(tmp_path: Path) -> None:
    straight = train_run(tmp_path / "straight")
    drawn = []

    def killed_at_step_25(generator: torch.Generator, size: int):
        drawn.append(1)
        if len(drawn) == 26:
            raise KeyboardInterrupt  # as if the process were stopped after the step-20 checkpoint
        return batch(generator, size)

    with pytest.raises(KeyboardInterrupt):
        train_run(tmp_path / "resumed", killed_at_step_25)
    resumed = train_run(tmp_path / "resumed")
    for a, b in zip(straight.parameters(), resumed.parameters()):
        assert torch.equal(a, b)
    assert "resumed from" in (tmp_path / "resumed" / "train.log").read_text()
    loss = Regression.forward(straight, *batch(torch.Generator().manual_seed(99), 64)).item()
    assert loss < 0.05
    state = torch.load(tmp_path / "straight" / "last.pt", weights_only=False)
    assert state["step"] == 100 and state["model_config"] == {"kind": "test"}


def test_fine_tuning_starts_from_the_init_weights_and_a_resume_ignores_them(tmp_path: Path) -> None:
    trained = train_run(tmp_path / "first")
    zero_steps = dataclasses.replace(CONFIG, steps=0)
    fresh = Regression()
    train(fresh, {"kind": "test"}, batch, lambda m: {}, zero_steps, tmp_path / "tuned",
          init=tmp_path / "first" / "last.pt")
    assert all(torch.equal(a, b) for a, b in zip(trained.parameters(), fresh.parameters()))
    # A run folder with its own checkpoint resumes from it; `init` (here a file that is not there) is not read.
    resumed = Regression()
    train(resumed, {"kind": "test"}, batch, lambda m: {}, CONFIG, tmp_path / "first", init=tmp_path / "missing.pt")
    assert all(torch.equal(a, b) for a, b in zip(trained.parameters(), resumed.parameters()))


class WiderRegression(Regression):
    """Regression with one layer more, as a fine-tune that adds a layer to a trained model."""

    def __init__(self) -> None:
        super().__init__()
        self.extra = torch.nn.Linear(4, 1)


def test_fine_tuning_may_add_parameters_but_must_fit_every_one_it_loads(tmp_path: Path) -> None:
    trained = train_run(tmp_path / "first")
    zero_steps = dataclasses.replace(CONFIG, steps=0)
    wider = WiderRegression()
    extra = wider.extra.weight.detach().clone()
    train(wider, {"kind": "test"}, batch, lambda m: {}, zero_steps, tmp_path / "wider", init=tmp_path / "first" / "last.pt")
    assert torch.equal(wider.linear.weight, trained.linear.weight) and torch.equal(wider.extra.weight, extra)
    # The other way round the checkpoint has a layer the model lacks: refused, not silently dropped.
    train(WiderRegression(), {"kind": "test"}, batch, lambda m: {}, dataclasses.replace(CONFIG, steps=1),
          tmp_path / "second")
    with pytest.raises(RigcliError, match="extra.weight"):
        train(Regression(), {"kind": "test"}, batch, lambda m: {}, zero_steps, tmp_path / "narrow",
              init=tmp_path / "second" / "last.pt")


def test_a_checkpoint_of_another_kind_is_refused_in_one_line(tmp_path: Path) -> None:
    trained = train_run(tmp_path / "run")
    weights, config = read_checkpoint(tmp_path / "run" / "last.pt", "test")
    assert config == {} and torch.equal(weights["linear.weight"], trained.linear.weight)
    with pytest.raises(RigcliError, match="is a test checkpoint, not a skeleton one"):
        read_checkpoint(tmp_path / "run" / "last.pt", "skeleton")


def test_each_torchrun_rank_binds_its_own_gpu(monkeypatch) -> None:
    bound = []
    monkeypatch.setattr(torch.cuda, "set_device", bound.append)
    monkeypatch.setenv("LOCAL_RANK", "3")
    assert rank_device("cuda") == "cuda:3" and bound == ["cuda:3"]
    assert rank_device("cpu") == "cpu" and bound == ["cuda:3"]
    monkeypatch.delenv("LOCAL_RANK")
    assert rank_device("cuda:1") == "cuda:1"


@pytest.mark.parametrize(
    ("trainer", "data"),
    [("selector", "dataset shards"), ("root", "NAME_rig.txt"), ("keep", "NAME_rig.txt"), ("refiner", "NAME_rig.txt"),
     ("landmarks", "MANIFEST.tsv"), ("landmark-surface", "MANIFEST.tsv"), ("up", "upright OBJs")],
)
def test_each_trainer_says_what_its_data_folder_holds(trainer: str, data: str) -> None:
    from click.testing import CliRunner

    from rigcli.cli.train import command

    result = CliRunner().invoke(command, [trainer, "--help"], terminal_width=1000)
    assert result.exit_code == 0
    line = next(line for line in result.output.splitlines() if "--data" in line)
    assert data in line
