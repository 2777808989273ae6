"""Imitation training of pick and place with the multi-view loss; checkpointed and resumable.

Each step samples demonstrations with the run's own numpy Generator (no global RNG), batches the
positive view with negative views of the same scene, and minimises equation 5 for pick and for
place (full resolution, plus the coarse-resolution place loss that trains the coarse search pass).
Checkpoints (model, optimizer, step, RNG states) are written to a temporary file and moved over
``last.pt`` with ``os.replace``, so a crash never leaves a torn checkpoint; a run started with the
same ``checkpoint_dir`` resumes from it and reaches the same state as an uninterrupted run.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mira_policy.agent import MiraAgent
from mira_policy.dataset import DemoDataset, TrainingExample
from mira_policy.models.losses import pick_loss, place_loss
from mira_policy.models.transport import fft_correlate

CHECKPOINT_NAME = "last.pt"


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 1000
    learning_rate: float = 1e-4
    batch_demos: int = 1  # demonstrations per optimiser step (each with its own softmax)
    seed: int = 0
    multiview_negatives: bool = True  # False: the ablation, softmax over the positive view only
    coarse_place_weight: float = 0.5
    # Negative views in the full-resolution place loss too. Off: they enter the place loss at the
    # coarse level only (where inference chooses the place view); the full-resolution term is over
    # the positive view, which makes a training step about twice as fast on CPU (the 36-rotation
    # FFT correlation dominates it).
    fine_place_negatives: bool = True
    checkpoint_dir: str | None = None
    checkpoint_every: int = 100
    device: str = "auto"  # "auto": CUDA when present, else CPU


@dataclass(frozen=True)
class TrainProgress:
    step: int  # steps done
    steps: int
    loss: float
    pick_loss: float
    place_loss: float
    elapsed_s: float


@dataclass(frozen=True)
class TrainResult:
    steps_done: int
    resumed_from_step: int | None
    last_loss: float
    checkpoint_path: str | None


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def save_checkpoint(
    path: str | Path, agent: MiraAgent, optimizer: torch.optim.Optimizer, step: int, rng: np.random.Generator
) -> None:
    """Atomic: a reader sees the previous checkpoint or this one, never part of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "step": step,
        "agent": agent.state_dict(),
        "optimizer": optimizer.state_dict(),
        "numpy_rng": rng.bit_generator.state,  # training draws only from this Generator
    }
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def load_checkpoint(
    path: str | Path,
    agent: MiraAgent,
    optimizer: torch.optim.Optimizer | None = None,
    rng: np.random.Generator | None = None,
) -> int:
    """Restores what ``save_checkpoint`` wrote (into the given objects); returns the step."""
    state = torch.load(path, map_location=next(agent.parameters()).device, weights_only=True)
    agent.load_state_dict(state["agent"])
    if optimizer is not None:
        optimizer.load_state_dict(state["optimizer"])
    if rng is not None:
        rng.bit_generator.state = state["numpy_rng"]
    return int(state["step"])


def example_losses(
    agent: MiraAgent,
    ex: TrainingExample,
    multiview_negatives: bool,
    coarse_place_weight: float,
    device: torch.device,
    fine_place_negatives: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(pick loss, place loss) of one example; without multi-view negatives only the positive view is run."""
    n = None if multiview_negatives else 1
    pick_in, place_in = ex.pick_inputs[:n].to(device), ex.place_inputs[:n].to(device)
    pl, ql = ex.pick_label, ex.place_label
    l_pick = pick_loss(agent.pick_net(pick_in), pl.view_index, pl.u, pl.v, multiview_negatives)
    tr = agent.transport
    query = tr.query(ex.pick_view_input.to(device))
    keys = tr.key(place_in)
    fine_negatives = multiview_negatives and fine_place_negatives
    fine_keys = keys if fine_negatives else keys[ql.view_index : ql.view_index + 1]
    logits = fft_correlate(fine_keys, tr.kernels(query, ex.pick_uv))
    l_place = place_loss(logits, ql.view_index if fine_negatives else 0, ql.u, ql.v, ql.rotation_bin, fine_negatives)
    if coarse_place_weight > 0.0:
        s = tr.config.coarse_factor
        coarse = fft_correlate(tr.coarse_keys(keys), tr.kernels(query, ex.pick_uv, coarse=True))
        l_coarse = place_loss(coarse, ql.view_index, ql.u // s, ql.v // s, ql.rotation_bin, multiview_negatives)
        l_place = l_place + coarse_place_weight * l_coarse
    return l_pick, l_place


def train(
    agent: MiraAgent,
    dataset: DemoDataset,
    config: TrainConfig = TrainConfig(),
    progress: Callable[[TrainProgress], None] | None = None,
) -> TrainResult:
    device = resolve_device(config.device)
    agent.to(device=device, memory_format=torch.contiguous_format)
    agent.train()
    optimizer = torch.optim.Adam(agent.parameters(), lr=config.learning_rate)
    rng = np.random.default_rng(config.seed)
    step, resumed = 0, None
    ckpt = Path(config.checkpoint_dir) / CHECKPOINT_NAME if config.checkpoint_dir else None
    if ckpt is not None and ckpt.exists():
        step = resumed = load_checkpoint(ckpt, agent, optimizer, rng)
        for group in optimizer.param_groups:  # the resumed run's learning rate, not the saved one
            group["lr"] = config.learning_rate
    t0 = time.perf_counter()
    last = float("nan")
    while step < config.steps:
        optimizer.zero_grad(set_to_none=True)
        pick_total, place_total = 0.0, 0.0
        for index in rng.integers(len(dataset), size=config.batch_demos):
            ex = dataset.example(int(index), rng)
            l_pick, l_place = example_losses(
                agent, ex, config.multiview_negatives, config.coarse_place_weight, device, config.fine_place_negatives
            )
            ((l_pick + l_place) / config.batch_demos).backward()
            pick_total += l_pick.item() / config.batch_demos
            place_total += l_place.item() / config.batch_demos
        optimizer.step()
        step += 1
        last = pick_total + place_total
        if progress is not None:
            progress(TrainProgress(step, config.steps, last, pick_total, place_total, time.perf_counter() - t0))
        if ckpt is not None and (step % config.checkpoint_every == 0 or step == config.steps):
            save_checkpoint(ckpt, agent, optimizer, step, rng)
    return TrainResult(step, resumed, last, str(ckpt) if ckpt is not None else None)
