"""Imitation training of pick and place with the multi-view loss; checkpointed and resumable.

Each step samples demonstrations with the run's own numpy Generator (no global RNG), batches the
positive view with negative views of the same scene, and minimises equation 5 for pick and for
place (full resolution, plus the coarse-resolution place loss that trains the coarse search pass).
Checkpoints (model, optimizer, step, RNG states) are written to a temporary file and moved over
``last.pt`` with ``os.replace``, so a crash never leaves a torn checkpoint; a run started with the
same ``checkpoint_dir`` resumes from it and reaches the same state as an uninterrupted run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mira_common.atomic_file import atomic_write
from mira_common.torch_device import torch_device
from mira_policy.agent import MiraAgent
from mira_policy.dataset import DemoDataset, TrainingExample
from mira_policy.models.losses import pick_loss, place_loss
from mira_policy.models.transport import fft_correlate

CHECKPOINT_NAME = "last.pt"


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 1000
    learning_rate: float = 1e-4
    final_learning_rate: float | None = None  # set: linear decay from learning_rate to this at ``steps``
    batch_demos: int = 1  # demonstrations per optimiser step (each with its own softmax)
    seed: int = 0
    multiview_negatives: bool = True  # False: the ablation, softmax over the positive view only
    coarse_place_weight: float = 0.5
    # Negative views in the full-resolution place loss too. Off: they enter the place loss at the
    # coarse level only (where inference chooses the place view); the full-resolution term is over
    # the positive view, which makes a training step about twice as fast on CPU (the 36-rotation
    # FFT correlation dominates it).
    fine_place_negatives: bool = True
    # Rotations in the full-resolution place softmax: the demonstrated one and this many others,
    # drawn per step (0: all). The coarse term keeps every rotation; sampling cuts the step's FFT
    # correlation cost by n_rotations / (1 + this).
    fine_place_rotations: int = 0
    # Hard negatives: every ``hard_mining_every`` steps the model scores ``hard_mining_views``
    # random candidate views of each demonstration (plus its current hard ones) and keeps the
    # ``hard_pool`` highest as that demonstration's hard views (the dataset draws up to its
    # ``n_hard_negatives`` from them). At test time the argmax runs over every view, so the views
    # the model mistakes for the positive are the ones it must learn against. 0: off.
    hard_mining_every: int = 0
    hard_mining_views: int = 40
    hard_pool: int = 6
    checkpoint_dir: str | None = None
    checkpoint_every: int = 100
    # Also keep a copy of the checkpoint every this many steps (``step-000400.pt`` beside
    # ``last.pt``), so the step to ship can be chosen on held-out layouts afterwards. 0: off.
    keep_every: int = 0
    # A new run (no checkpoint in ``checkpoint_dir`` yet) starts from these weights, with a fresh
    # optimiser and step 0: fine-tuning a trained agent on other loss settings. Ignored on resume.
    init_from: str | None = None
    # False: the pick network's weights stay as they start (init_from) and only the Transport
    # learns, so a change to the place is measured with the very pick it is paired with; the pick
    # loss is still computed, for the progress line, but without gradients (faster steps).
    train_pick: bool = True
    device: str = "auto"  # "auto": CUDA when present, else CPU


@dataclass(frozen=True)
class TrainProgress:
    step: int  # steps done
    steps: int
    loss: float
    pick_loss: float
    place_loss: float
    elapsed_s: float
    learning_rate: float


@dataclass(frozen=True)
class TrainResult:
    steps_done: int
    resumed_from_step: int | None
    last_loss: float
    checkpoint_path: str | None


def learning_rate_at(config: TrainConfig, step: int) -> float:
    """The rate of the step after ``step`` steps (a resumed run uses its own config, not the saved rate)."""
    if config.final_learning_rate is None or config.steps <= 1:
        return config.learning_rate
    frac = min(1.0, step / (config.steps - 1))
    return config.learning_rate + frac * (config.final_learning_rate - config.learning_rate)


def snapshot_path(last: Path, step: int) -> Path:
    """Where ``keep_every`` keeps the checkpoint of ``step``, beside ``last`` (and its run.json)."""
    return last.with_name(f"step-{step:06d}.pt")


def save_checkpoint(
    path: str | Path,
    agent: MiraAgent,
    optimizer: torch.optim.Optimizer,
    step: int,
    rng: np.random.Generator,
    hard_views: dict | None = None,
) -> None:
    """Atomic: a reader sees the previous checkpoint or this one, never part of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "step": step,
        "agent": agent.state_dict(),
        "optimizer": optimizer.state_dict(),
        "numpy_rng": rng.bit_generator.state,  # training draws only from this Generator
        "hard_views": {int(k): [list(p), list(q)] for k, (p, q) in (hard_views or {}).items()},
    }
    save_state_atomic(path, state)


def save_state_atomic(path: Path, state: dict) -> None:
    """``torch.save`` through a synced temporary file and a rename: never a torn checkpoint."""
    with atomic_write(path) as f:
        torch.save(state, f)


def load_checkpoint(
    path: str | Path,
    agent: MiraAgent,
    optimizer: torch.optim.Optimizer | None = None,
    rng: np.random.Generator | None = None,
    dataset: DemoDataset | None = None,
    add_coarse_networks: bool = False,
) -> int:
    """Restores what ``save_checkpoint`` wrote (into the given objects); returns the step.

    ``add_coarse_networks``: weights of an agent without coarse Transport networks may fill an
    agent with them; they start as copies of the query and key networks (what the coarse pass
    used): a run adding them to a trained agent (``init_from``)."""
    state = torch.load(path, map_location=next(agent.parameters()).device, weights_only=True)
    weights = state["agent"]
    if add_coarse_networks and agent.transport.coarse_query is not None:
        prefixes = {"transport.query.": "transport.coarse_query.", "transport.key.": "transport.coarse_key."}
        copies = {}
        for name, value in weights.items():
            for old, new in prefixes.items():
                if name.startswith(old):
                    copies.setdefault(new + name[len(old) :], value.clone())
        weights = {**copies, **weights}  # the checkpoint's own coarse networks, where it has them
    agent.load_state_dict(weights)
    if optimizer is not None:
        optimizer.load_state_dict(state["optimizer"])
    if rng is not None:
        rng.bit_generator.state = state["numpy_rng"]
    if dataset is not None:
        for index, (pick, place) in state.get("hard_views", {}).items():
            dataset.set_hard_views(int(index), pick, place)
    return int(state["step"])


def _memory_format(agent: MiraAgent, device: torch.device) -> torch.memory_format:
    # channels-last convolutions are ~2x faster forward and backward on CPU
    return torch.channels_last if agent.config.channels_last and device.type == "cpu" else torch.contiguous_format


@torch.no_grad()
def mine_hard_views(
    agent: MiraAgent, dataset: DemoDataset, index: int, rng: np.random.Generator, config: TrainConfig
) -> tuple[list[int], list[int]]:
    """The candidate views of demonstration ``index`` the current model scores highest, for pick and place.

    A view's score is its best pick value, and for place its best coarse Transport value for the
    demonstrated pick (the coarse pass is what chooses the place view at inference). With
    ``config.train_pick`` off the pick's hard views are left as they were.
    """
    x = dataset.inputs(index)
    pick_label = dataset.label(index, "pick")
    old_pick, old_place = dataset.hard_views.get(index, ((), ()))

    def scanned(kind: str, old: tuple[int, ...]) -> list[int]:
        candidates = dataset.negative_candidates(index, kind)
        k = min(config.hard_mining_views, len(candidates))
        drawn = {int(i) for i in rng.choice(candidates, size=k, replace=False)}
        return sorted(drawn | {i for i in old if i in candidates})

    def top(views: list[int], scores: torch.Tensor) -> list[int]:
        order = torch.argsort(scores, descending=True)[: config.hard_pool]
        return [views[int(i)] for i in order]

    # the agent's own view-batched passes and coarse Transport scores: what inference ranks views by
    if config.train_pick:
        pick_views = scanned("pick", old_pick)
        hard_pick = top(pick_views, agent.run_batched(agent.pick_net, x[pick_views]).flatten(1).amax(1))
    else:
        hard_pick = list(old_pick)  # a frozen pick learns nothing from them: not worth its passes
    place_views = scanned("place", old_place)
    p = pick_label.view_index
    place_scores = agent.coarse_place_view_scores(x[p : p + 1], (pick_label.u, pick_label.v), x[place_views])
    return hard_pick, top(place_views, place_scores)


def sampled_rotations(label_bin: int, n_rotations: int, k: int, rng: np.random.Generator) -> list[int]:
    """``k`` rotation bins other than ``label_bin`` drawn at random."""
    rest = [r for r in range(n_rotations) if r != label_bin]
    return [int(r) for r in rng.choice(rest, size=k, replace=False)]


def example_losses(
    agent: MiraAgent,
    ex: TrainingExample,
    multiview_negatives: bool,
    coarse_place_weight: float,
    device: torch.device,
    fine_place_negatives: bool = True,
    fine_place_rotations: int = 0,
    rng: np.random.Generator | None = None,
    train_pick: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(pick loss, place loss) of one example; without multi-view negatives only the positive view is run.

    ``fine_place_rotations > 0`` (needs ``rng``) keeps the demonstrated rotation and that many others
    drawn at random in the full-resolution place softmax.
    """
    n = None if multiview_negatives else 1
    fmt = _memory_format(agent, device)
    pick_in = ex.pick_inputs[:n].to(device).contiguous(memory_format=fmt)
    place_in = ex.place_inputs[:n].to(device).contiguous(memory_format=fmt)
    pl, ql = ex.pick_label, ex.place_label
    with torch.set_grad_enabled(train_pick and torch.is_grad_enabled()):
        l_pick = pick_loss(agent.pick_net(pick_in), pl.view_index, pl.u, pl.v, multiview_negatives)
    tr = agent.transport
    pick_view = ex.pick_view_input.to(device).contiguous(memory_format=fmt)
    query = tr.query(pick_view)
    fine_negatives = multiview_negatives and fine_place_negatives
    if tr.coarse_key is None:  # the coarse term below needs these key features of every place view
        keys = tr.key(place_in)
        fine_keys = keys if fine_negatives else keys[ql.view_index : ql.view_index + 1]
    else:
        fine_keys = tr.key(place_in if fine_negatives else place_in[ql.view_index : ql.view_index + 1])
    kernels, label_bin = tr.kernels(query, ex.pick_uv), ql.rotation_bin
    n_rot = kernels.shape[0]
    if 0 < fine_place_rotations < n_rot - 1:
        if rng is None:
            raise ValueError("fine_place_rotations needs an rng")
        others = sampled_rotations(label_bin, n_rot, fine_place_rotations, rng)
        kernels, label_bin = kernels[[label_bin, *others]], 0
    logits = fft_correlate(fine_keys, kernels)
    l_place = place_loss(logits, ql.view_index if fine_negatives else 0, ql.u, ql.v, label_bin, fine_negatives)
    if coarse_place_weight > 0.0:
        s = tr.config.coarse_factor
        if tr.coarse_query is not None:  # the coarse pass's own networks (models/transport.py)
            query, keys = tr.coarse_query(pick_view), tr.coarse_key(place_in)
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
    if agent.config.pick_ensemble > 1:
        raise ValueError("an assembled pick ensemble is not trained: train its members, then assemble them again")
    device = torch_device(config.device)
    agent.to(device=device, memory_format=_memory_format(agent, device))
    agent.train()
    learnt = [p for name, p in agent.named_parameters() if config.train_pick or not name.startswith("pick_net.")]
    optimizer = torch.optim.Adam(learnt, lr=config.learning_rate)
    rng = np.random.default_rng(config.seed)
    step, resumed = 0, None
    ckpt = Path(config.checkpoint_dir) / CHECKPOINT_NAME if config.checkpoint_dir else None
    if ckpt is not None and ckpt.exists():
        step = resumed = load_checkpoint(ckpt, agent, optimizer, rng, dataset)
    elif config.init_from is not None:
        load_checkpoint(config.init_from, agent, add_coarse_networks=True)
    t0 = time.perf_counter()
    last = float("nan")
    while step < config.steps:
        # from step 0 too when the weights start trained (init_from): they can rank the views already
        mine_now = step > 0 or config.init_from is not None
        if config.hard_mining_every > 0 and mine_now and step % config.hard_mining_every == 0:
            for index in range(len(dataset)):
                dataset.set_hard_views(index, *mine_hard_views(agent, dataset, index, rng, config))
        lr = learning_rate_at(config, step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        optimizer.zero_grad(set_to_none=True)
        pick_total, place_total = 0.0, 0.0
        for index in rng.integers(len(dataset), size=config.batch_demos):
            ex = dataset.example(int(index), rng)
            l_pick, l_place = example_losses(
                agent,
                ex,
                config.multiview_negatives,
                config.coarse_place_weight,
                device,
                config.fine_place_negatives,
                config.fine_place_rotations,
                rng,
                config.train_pick,
            )
            ((l_pick + l_place) / config.batch_demos).backward()
            pick_total += l_pick.item() / config.batch_demos
            place_total += l_place.item() / config.batch_demos
        optimizer.step()
        step += 1
        last = pick_total + place_total
        if progress is not None:
            progress(TrainProgress(step, config.steps, last, pick_total, place_total, time.perf_counter() - t0, lr))
        if ckpt is not None and (step % config.checkpoint_every == 0 or step == config.steps):
            save_checkpoint(ckpt, agent, optimizer, step, rng, dataset.hard_views)
        if ckpt is not None and config.keep_every > 0 and step % config.keep_every == 0:
            save_checkpoint(snapshot_path(ckpt, step), agent, optimizer, step, rng, dataset.hard_views)
    return TrainResult(step, resumed, last, str(ckpt) if ckpt is not None else None)
