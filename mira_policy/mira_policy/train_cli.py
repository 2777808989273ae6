"""Train the MIRA agent on collected demonstrations.

    ros2 run mira_policy train --data data/demos/block-insertion-in-distribution \
        --out data/checkpoints/block-insertion-10demos --steps 2000 --seed 0 [--demos 10] [--no-multiview-negatives]

Writes ``<out>/last.pt`` atomically every ``--checkpoint-every`` steps and at the end, and
``<out>/run.json`` (command, seed, data, the episodes' seeds, steps, the agent config); run the same
command again to resume from the checkpoint; ``--keep-every N`` also keeps
``<out>/step-NNNNNN.pt`` every N steps, to choose the step on held-out layouts
(``bench/policy_fit.py --checkpoint``). ``--init-from CKPT`` starts a new run from another run's
weights (fine-tuning with other loss settings). CPU by default when no GPU, CUDA when present.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from mira_common.atomic_file import atomic_write
from mira_common.torch_device import torch_device
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.augment import ROTATION_FILLS
from mira_policy.checkpoints import (
    CheckpointUnusable,
    agent_config_from_dict,
    read_run_info,
    read_trained_checkpoint,
    write_run_info,
)
from mira_policy.dataset import DemoDataset
from mira_policy.episodes import EpisodeDirectory, load_episode, seeds_of_other_splits, surface_offset_m
from mira_policy.inputs import InputConfig
from mira_policy.training import CHECKPOINT_NAME, TrainConfig, TrainProgress, train

# A larger median offset means the renders are wrong, not that the parts are thick: never let
# a broken fit move every answer by decimetres (the largest real one, a part seated in its
# slot above the slot floor, is ~3 cm).
MAX_SURFACE_OFFSET_M = 0.05


def clamped_offset_m(kind: str, values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    if not finite:
        return 0.0
    median = float(np.median(finite))
    if abs(median) > MAX_SURFACE_OFFSET_M:
        print(
            f"train: {kind} surface offset {median * 1e3:.0f} mm is implausible (renders off?); using 0",
            file=sys.stderr,
        )
        return 0.0
    return median


def agent_config(
    transport_width: int | None = None,
    transport_levels: int | None = None,
    coarse_networks: bool = False,
    table_relative: bool = False,
    transport_relief: bool = False,
    no_surface_rgb: float | None = None,
    pick_relief: bool = False,
    mask_table: bool = False,
) -> AgentConfig:
    """The default agent, with the Transport's query and key networks resized, the inputs measured
    from the table, the Transport or the pick reading the relief and no-surface pixels one grey
    where asked."""
    config = AgentConfig()
    inputs = dataclasses.replace(
        config.inputs,
        table_relative=table_relative,
        transport_relief=transport_relief,
        pick_relief=pick_relief,
        mask_table=mask_table,
        no_surface_rgb=no_surface_rgb,
    )
    fcn = config.transport.fcn
    fcn = dataclasses.replace(
        fcn,
        base_width=fcn.base_width if transport_width is None else transport_width,
        levels=fcn.levels if transport_levels is None else transport_levels,
    )
    return with_input_channels(
        dataclasses.replace(
            config, transport=dataclasses.replace(config.transport, fcn=fcn, coarse_networks=coarse_networks)
        ),
        inputs,
    )


def with_input_channels(config: AgentConfig, inputs: InputConfig) -> AgentConfig:
    """``config`` with ``inputs``, each network reading its channels of them (all of them, unnamed,
    where there is no relief channel: the configuration of the checkpoints from before it)."""
    relief = inputs.relief_channel
    pick_fcn = dataclasses.replace(config.pick.fcn, input_channels=inputs.pick_channels if relief else None)
    transport_fcn = dataclasses.replace(
        config.transport.fcn, input_channels=inputs.transport_channels if relief else None
    )
    return dataclasses.replace(
        config,
        inputs=inputs,
        pick=dataclasses.replace(config.pick, fcn=pick_fcn),
        transport=dataclasses.replace(config.transport, fcn=transport_fcn),
    )


NO_SURFACE_GREY = 0.5  # mid-grey, zero once centred; 200-iteration fits leave the background at 0.4-0.6

INIT_NAME = "init.pt"  # the copy of the --init-from checkpoint a run started from


def copy_initial_weights(path: Path, out: Path, config: AgentConfig) -> dict | str:
    """Copy the checkpoint a new run starts from into ``out`` and return what run.json records of
    it (or why the run cannot start from it). The copy is what training loads, so the recorded
    digest and step are those of the weights used even while the source run goes on writing."""
    try:
        source = read_trained_checkpoint(path)
    except CheckpointUnusable as exc:
        return str(exc)
    source_config = source.config
    if source_config.transport.coarse_networks and not config.transport.coarse_networks:
        return "it has coarse Transport networks of its own (--coarse-networks)"
    # A run may give a trained agent coarse networks: they start as copies (training.load_checkpoint);
    # and it may re-express the inputs (same channels) for the networks to adapt to.
    # and the Transport or the pick may read the relief in the depth's place (same number of
    # channels), and no-surface pixels may read one grey instead of the NeRF's background.
    added = dataclasses.replace(source_config.transport, coarse_networks=config.transport.coarse_networks)
    inputs = dataclasses.replace(
        source_config.inputs,
        table_relative=config.inputs.table_relative,
        transport_relief=config.inputs.transport_relief,
        pick_relief=config.inputs.pick_relief,
        mask_table=config.inputs.mask_table,
        no_surface_rgb=config.inputs.no_surface_rgb,
    )
    if with_input_channels(dataclasses.replace(source_config, transport=added), inputs) != config:
        return "its networks are of another configuration (the --transport-* sizes, or the inputs)"
    with atomic_write(out / INIT_NAME) as f:
        f.write(source.data)
    return source.record


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="train", description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset directory written by collect_demos")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint directory")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0, help="weights initialisation and sampling seed")
    parser.add_argument("--demos", type=int, default=0, help="use the first N episodes by seed (0: all)")
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--final-lr", type=float, default=None, help="decay the rate linearly to this at --steps")
    parser.add_argument("--negatives", type=int, default=3, help="negative views batched with each positive")
    parser.add_argument(
        "--place-negatives", type=int, default=None, help="negative views of the place (default: --negatives)"
    )
    parser.add_argument(
        "--transport-width", type=int, default=None, help="Transport query/key networks' full-resolution channels"
    )
    parser.add_argument(
        "--transport-levels", type=int, default=None, help="Transport query/key networks' resolution levels"
    )
    parser.add_argument(
        "--coarse-networks",
        action="store_true",
        help="the Transport's coarse pass (which chooses the place view) gets query and key networks of its own",
    )
    parser.add_argument(
        "--table-relative-depth",
        action="store_true",
        help="depth inputs measured from the table plane and no slope on the table (mira_policy.inputs): "
        "the table looks the same from every view",
    )
    parser.add_argument(
        "--transport-relief",
        action="store_true",
        help="the Transport's networks read the depth's relief (zero on any plane) instead of the depth "
        "(mira_policy.inputs); the pick's inputs stay as they are",
    )
    parser.add_argument(
        "--pick-relief",
        action="store_true",
        help="the pick network reads the depth's relief instead of the depth (mira_policy.inputs): the table-"
        "relative depth tells a steep view, the relief of a part's top face is the same at any tilt",
    )
    parser.add_argument(
        "--mask-table",
        action="store_true",
        help="every input channel reads zero where the view sees the table (needs --table-relative-depth; "
        "mira_policy.inputs): the table's look tells the view's tilt",
    )
    parser.add_argument(
        "--no-surface-grey",
        action="store_true",
        help="pixels where the render hit no surface read mid-grey, not the NeRF's background colour, which "
        "longer fits learn (in some views far darker; mira_policy.inputs)",
    )
    parser.add_argument(
        "--freeze-pick",
        action="store_true",
        help="keep the pick network's weights as --init-from has them and train the Transport alone",
    )
    parser.add_argument(
        "--no-multiview-negatives", action="store_true", help="ablation: softmax over the positive view"
    )
    parser.add_argument(
        "--coarse-place-negatives-only",
        action="store_true",
        help="negative views in the coarse place loss only (about 2x faster steps on CPU)",
    )
    parser.add_argument(
        "--no-rotation-augmentation", action="store_true", help="train on the rendered views as they are"
    )
    parser.add_argument(
        "--place-rotation-augmentation",
        action="store_true",
        help="also turn the place views on their own by whole rotation bins, the label's bin with them",
    )
    parser.add_argument(
        "--rotation-fill",
        choices=ROTATION_FILLS,
        default="zeros",
        help="what the pixels turned in from outside a view read: a flat grey table, or the view mirrored "
        "at its border (the corners of real views then look like something seen in training)",
    )
    parser.add_argument(
        "--fine-place-rotations",
        type=int,
        default=0,
        help="rotations besides the demonstrated one in the full-resolution place softmax (0: all)",
    )
    parser.add_argument(
        "--turn-negatives",
        action="store_true",
        help="with --fine-place-rotations, always keep the demonstrated rotation's quarter and half turns "
        "among the sampled ones",
    )
    parser.add_argument(
        "--hard-negatives", type=int, default=0, help="negatives per example drawn from the mined hard views"
    )
    parser.add_argument(
        "--place-hard-negatives",
        type=int,
        default=None,
        help="of the place negatives, this many from the mined hard views (default: --hard-negatives)",
    )
    parser.add_argument("--hard-mining-every", type=int, default=200, help="steps between hard-view mining passes")
    parser.add_argument(
        "--coarse-place-weight",
        type=float,
        default=TrainConfig.coarse_place_weight,
        help="weight of the coarse place loss (the pass that chooses the place view)",
    )
    parser.add_argument(
        "--init-from",
        type=Path,
        default=None,
        help="start a new run from this checkpoint's weights (same network sizes; fresh optimiser, step 0)",
    )
    parser.add_argument(
        "--near-positive-deg",
        type=float,
        default=0.0,
        help="views within this angle of the positive view are never negatives",
    )
    parser.add_argument(
        "--pick-offset-px",
        type=float,
        default=0.0,
        help="half the Transport examples use a pick up to this far off the label, the place moved to match",
    )
    parser.add_argument(
        "--pick-view-switch-deg",
        type=float,
        default=0.0,
        help="half the Transport examples ask from another rendered view within this angle of the pick view "
        "(the same point, the cup turned as that view), the place label re-expressed for that grasp",
    )
    parser.add_argument("--checkpoint-every", type=int, default=100)
    parser.add_argument(
        "--keep-every",
        type=int,
        default=0,
        help="also keep <out>/step-NNNNNN.pt every this many steps (to choose the step on held-out layouts)",
    )
    parser.add_argument("--device", default="auto", help="auto (CUDA when present) | cpu | cuda")
    args = parser.parse_args(argv)
    if args.mask_table and not args.table_relative_depth:
        parser.error("--mask-table needs --table-relative-depth (the table is found from it)")

    config = agent_config(
        args.transport_width,
        args.transport_levels,
        args.coarse_networks,
        args.table_relative_depth,
        args.transport_relief,
        NO_SURFACE_GREY if args.no_surface_grey else None,
        pick_relief=args.pick_relief,
        mask_table=args.mask_table,
    )
    source = EpisodeDirectory(args.data, config.transport.n_rotations, limit=args.demos or None)
    if len(source) == 0:
        print(f"train: no complete episodes in {args.data}", file=sys.stderr)
        return 1
    held_out = seeds_of_other_splits(args.data, "train")
    if held_out:
        print(f"train: {args.data} holds test or validation episodes (seeds {held_out}); train on train seeds only",
              file=sys.stderr)  # fmt: skip
        return 1
    previous = read_run_info(args.out / CHECKPOINT_NAME)
    if previous is not None and previous.get("episode_seeds") != source.seeds():
        print(f"train: {args.out} was trained on other episodes {previous.get('episode_seeds')}", file=sys.stderr)
        return 1
    if (
        previous is not None
        and "agent_config" in previous
        and agent_config_from_dict(previous["agent_config"]) != config
    ):
        print(f"train: {args.out} holds networks of another configuration; choose another --out", file=sys.stderr)
        return 1
    if args.freeze_pick and args.init_from is None:
        print("train: --freeze-pick keeps trained pick weights: it needs --init-from", file=sys.stderr)
        return 1
    if previous is not None and previous.get("freeze_pick", False) != args.freeze_pick:
        print(f"train: {args.out} was trained with freeze_pick={previous.get('freeze_pick', False)}; "
              "resume it the same way or choose another --out", file=sys.stderr)  # fmt: skip
        return 1
    init_from = None
    if args.init_from is not None and (args.out / CHECKPOINT_NAME).is_file():
        started_from = (previous or {}).get("init_from", {}).get("checkpoint")
        if started_from != str(args.init_from):
            print(f"train: {args.out} was not started from {args.init_from} (from {started_from})", file=sys.stderr)
            return 1
    elif args.init_from is not None:
        init_from = copy_initial_weights(args.init_from, args.out, config)
        if isinstance(init_from, str):
            print(f"train: --init-from {args.init_from}: {init_from}", file=sys.stderr)
            return 1
    place_hard_negatives = args.hard_negatives if args.place_hard_negatives is None else args.place_hard_negatives
    mining_every = args.hard_mining_every if args.hard_negatives or place_hard_negatives else 0
    offsets = {"pick": [], "place": []}
    projections = set()
    for path in source.paths:
        episode = load_episode(path)
        projections.update(view.projection for view in episode.views)
        offsets["pick"].append(surface_offset_m(episode.depth_m, episode.pick, "pick"))
        offsets["place"].append(surface_offset_m(episode.depth_m, episode.place, "place"))
    if len(projections) != 1:
        print(f"train: episodes mix projections {sorted(projections)}", file=sys.stderr)
        return 1
    info = {
        "command": "train " + shlex.join(argv),
        "seed": args.seed,
        "data": str(args.data),
        "episodes": len(source),
        "episode_seeds": source.seeds(),
        "steps": args.steps,
        "learning_rate": args.lr,
        "final_learning_rate": args.final_lr,
        "negatives": args.negatives,
        "place_negatives": args.negatives if args.place_negatives is None else args.place_negatives,
        "multiview_negatives": not args.no_multiview_negatives,
        "rotation_augmentation": not args.no_rotation_augmentation,
        "place_rotation_augmentation": args.place_rotation_augmentation,
        "rotation_fill": args.rotation_fill,
        "fine_place_negatives": not args.coarse_place_negatives_only,
        "fine_place_rotations": args.fine_place_rotations,
        "turn_negatives": args.turn_negatives,
        "hard_negatives": args.hard_negatives,
        "place_hard_negatives": place_hard_negatives,
        "hard_mining_every": mining_every,
        "coarse_place_weight": args.coarse_place_weight,
        "near_positive_deg": args.near_positive_deg,
        "pick_offset_px": args.pick_offset_px,
        "pick_view_switch_deg": args.pick_view_switch_deg,
        "freeze_pick": args.freeze_pick,
        "projection": projections.pop(),  # of the demonstrations' views; the policy node renders the same
        "device": str(torch_device(args.device)),
        # Median rendered surface beyond the demonstrated tip at the label pixels: the policy moves its
        # poses back by these along the rays (render depth bias at picks; goal surface below the
        # released part at places).
        "surface_offsets_m": {k: clamped_offset_m(k, v) for k, v in offsets.items()},
    }
    if init_from is not None:
        info["init_from"] = init_from
    elif previous is not None and "init_from" in previous:
        info["init_from"] = previous["init_from"]
    if previous is not None and previous.get("command") and previous["command"] != info["command"]:
        # A resumed run continued with other settings: keep how the earlier steps were trained.
        earlier = {k: previous.get(k) for k in ("command", "steps_done", "last_loss")}
        info["earlier_runs"] = [*previous.get("earlier_runs", []), earlier]
    elif previous is not None:
        info["earlier_runs"] = previous.get("earlier_runs", [])
    write_run_info(args.out, {**info, "status": "training"}, config)
    torch.manual_seed(args.seed)
    agent = MiraAgent(config)
    dataset = DemoDataset(
        source,
        n_negatives=args.negatives,
        input_config=config.inputs,
        rotation_augmentation=not args.no_rotation_augmentation,
        n_hard_negatives=args.hard_negatives,
        near_positive_rad=float(np.radians(args.near_positive_deg)),
        pick_offset_px=args.pick_offset_px,
        n_rotations=config.transport.n_rotations,
        n_place_negatives=args.place_negatives,
        n_place_hard_negatives=place_hard_negatives,
        place_rotation_augmentation=args.place_rotation_augmentation,
        rotation_fill=args.rotation_fill,
        pick_view_switch_rad=float(np.radians(args.pick_view_switch_deg)),
    )
    train_config = TrainConfig(
        steps=args.steps,
        learning_rate=args.lr,
        final_learning_rate=args.final_lr,
        seed=args.seed,
        multiview_negatives=not args.no_multiview_negatives,
        checkpoint_dir=str(args.out),
        checkpoint_every=args.checkpoint_every,
        keep_every=args.keep_every,
        device=args.device,
        fine_place_negatives=not args.coarse_place_negatives_only,
        fine_place_rotations=args.fine_place_rotations,
        turn_negatives=args.turn_negatives,
        hard_mining_every=mining_every,
        coarse_place_weight=args.coarse_place_weight,
        init_from=str(args.out / INIT_NAME) if init_from is not None else None,
        train_pick=not args.freeze_pick,
    )
    every = max(1, args.steps // 50)
    window: list[float] = []

    def progress(p: TrainProgress) -> None:
        window.append(p.loss)
        if p.step % every == 0 or p.step == p.steps:
            mean = sum(window) / len(window)
            window.clear()
            print(
                f"step {p.step}/{p.steps}: loss {mean:.3f} (pick {p.pick_loss:.3f}, place {p.place_loss:.3f}), "
                f"{p.elapsed_s:.0f} s",
                flush=True,
            )

    t0 = time.monotonic()
    print(f"train: {len(source)} episodes (seeds {source.seeds()}) on {info['device']}", flush=True)
    print(f"train: surface offsets at the labels {info['surface_offsets_m']} m", flush=True)
    if (args.out / CHECKPOINT_NAME).is_file():
        print(f"train: resuming from {args.out / CHECKPOINT_NAME}", flush=True)
    result = train(agent, dataset, train_config, progress)
    write_run_info(
        args.out,
        {**info, "status": "done", "steps_done": result.steps_done, "last_loss": result.last_loss,
         "wall_s_last_run": round(time.monotonic() - t0, 1)},
        config,
    )  # fmt: skip
    print(f"train: {result.steps_done} steps, last loss {result.last_loss:.3f}; checkpoint {result.checkpoint_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
