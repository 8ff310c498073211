"""The training loop every model's trainer shares: AdamW with warm-up and cosine decay, clipping, bf16
autocast, checkpoints with exact resume, periodic validation, a log file, and DistributedDataParallel
when launched by `torchrun`.

A task supplies what differs: the model, how to draw a training batch for a step, and how to
validate. Batches are drawn from a step-seeded generator, so a resumed run sees exactly the
batches an uninterrupted one would have.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

from rigcli.errors import RigcliError
from rigcli.models import read_checkpoint

log = logging.getLogger("rigcli")


@dataclass
class TrainConfig:
    steps: int = 20_000
    batch_size: int = 16
    learning_rate: float = 3e-4
    min_learning_rate: float = 3e-5
    warmup_steps: int = 500
    weight_decay: float = 0.05
    clip: float = 1.0
    bf16: bool | None = None  # bfloat16 autocast; None: where the device computes it natively
    checkpoint_every: int = 500
    validate_every: int = 1000
    seed: int = 0


def learning_rate(step: int, config: TrainConfig) -> float:
    """Linear warm-up to the peak, then cosine decay to the floor at the last step."""
    if step < config.warmup_steps:
        return config.learning_rate * (step + 1) / config.warmup_steps
    progress = min(1.0, (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps))
    return config.min_learning_rate + 0.5 * (config.learning_rate - config.min_learning_rate) * (
        1 + math.cos(math.pi * progress)
    )


def rank_device(device: str) -> str:
    """The device this process trains on: under `torchrun` a CUDA device becomes this rank's own
    GPU (`LOCAL_RANK`), bound before the process group starts so NCCL uses it too."""
    if torch.device(device).type != "cuda" or "LOCAL_RANK" not in os.environ:
        return device
    device = f"cuda:{int(os.environ['LOCAL_RANK'])}"
    torch.cuda.set_device(device)
    return device


def distributed_rank() -> tuple[int, int]:
    """(rank, world size), joining the process group when `torchrun` started us."""
    if "WORLD_SIZE" not in os.environ or int(os.environ["WORLD_SIZE"]) == 1:
        return 0, 1
    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), dist.get_world_size()


def own_loss(model: torch.nn.Module, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The objective of a model whose forward pass returns its own loss."""
    return model(*inputs)


def train(
    model: torch.nn.Module,
    model_config: dict,
    batch: Callable[[torch.Generator, int], tuple],
    validate: Callable[[torch.nn.Module], dict[str, float]],
    config: TrainConfig,
    out: Path,
    device: str = "cpu",
    objective: Callable[[torch.nn.Module, tuple], torch.Tensor] = own_loss,
    init: Path | None = None,
) -> Path:
    """Train `model` to minimize `objective(model, batch)` and return the final checkpoint path.

    `batch(generator, size)` draws one training batch; `validate(model)` returns metrics. Resumes
    from `out/last.pt` when it exists; otherwise starts from `init`'s weights when given (a fresh
    optimizer and schedule: fine-tuning); parameters `init` lacks keep their initialization (a
    fine-tune may add layers), but every parameter it has must fit. Checkpoints hold the model config, so a model can be
    rebuilt from the file alone.
    """
    out.mkdir(parents=True, exist_ok=True)
    with log_file(out / "train.log"):
        if init is not None and not (out / "last.pt").exists():
            weights, _ = read_checkpoint(init, model_config["kind"])
            missing, unexpected = model.load_state_dict(weights, strict=False)
            if unexpected:
                raise RigcliError(f"{init} has parameters this model lacks: {', '.join(unexpected)}")
            if missing:
                log.info("started from %s; new: %s", init, ", ".join(missing))
        return train_steps(model, model_config, batch, validate, config, out, device, objective)


@contextlib.contextmanager
def log_file(path: Path) -> Iterator[None]:
    """Progress lines go to `path` (as well as wherever the command sends them) while training."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        yield
    finally:
        log.removeHandler(handler)
        handler.close()


def train_steps(model, model_config, batch, validate, config, out, device, objective) -> Path:
    """The loop itself; see `train`."""
    device = rank_device(device)
    rank, world = distributed_rank()
    model.to(device)
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay, betas=(0.9, 0.95)
    )
    start = 0
    last = out / "last.pt"
    if last.exists():
        state = torch.load(last, map_location=device, weights_only=False)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start = state["step"]
        log.info("resumed from %s at step %d", last, start)
    on_gpu = torch.device(device).type == "cuda"
    wrapped = DistributedDataParallel(model, device_ids=[device] if on_gpu else None) if world > 1 else model
    bf16 = native_bf16(device) if config.bf16 is None else config.bf16
    log.info("bf16 autocast %s", "on" if bf16 else "off")
    autocast = torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16, enabled=bf16)

    steps_timed, clock = 0, time.perf_counter()
    for step in range(start, config.steps):
        generator = torch.Generator().manual_seed(config.seed * 1_000_003 + step * world + rank)
        inputs = [t.to(device) for t in batch(generator, config.batch_size)]
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(step, config)
        with autocast:
            loss = objective(wrapped, inputs)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        norm = torch.nn.utils.clip_grad_norm_(model.parameters(), config.clip)
        optimizer.step()
        steps_timed += 1
        done = step + 1
        if rank == 0 and (done % 50 == 0 or done == config.steps):
            elapsed = time.perf_counter() - clock
            log.info("step %d loss %.4f grad %.2f lr %.2e %.1f samples/s", done, loss.item(), norm,
                     learning_rate(step, config), steps_timed * config.batch_size * world / elapsed)
            steps_timed, clock = 0, time.perf_counter()
        if rank == 0 and (done % config.checkpoint_every == 0 or done == config.steps):
            save(model, optimizer, model_config, config, done, last)
        if rank == 0 and (done % config.validate_every == 0 or done == config.steps):
            model.eval()
            metrics = validate(model)
            model.train()
            log.info("validation at step %d: %s", done, json.dumps(metrics))
    if world > 1:
        dist.barrier()
    return last


def native_bf16(device: str) -> bool:
    """Whether bfloat16 is fast on `device`: a CUDA GPU that supports it, or a CPU with AVX512-BF16 or AMX.

    Elsewhere (AVX2 CPUs) bf16 is emulated, and a model trains slower with it than without.
    """
    if torch.device(device).type == "cuda":
        return torch.cuda.is_bf16_supported()
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def save(model: torch.nn.Module, optimizer: torch.optim.Optimizer, model_config: dict,
         config: TrainConfig, step: int, path: Path) -> None:
    """Write a checkpoint atomically: a killed run never leaves a half-written one."""
    temporary = path.with_suffix(".tmp")
    torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "model_config": model_config,
                "train_config": asdict(config), "step": step}, temporary)
    os.replace(temporary, path)
