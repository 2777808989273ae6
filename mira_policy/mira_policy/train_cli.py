"""Train the MIRA agent on collected demonstrations with a named recipe.

    ros2 run mira_policy train --data data/demos/bi-slot9-it800 --out data/checkpoints/bi10 [--recipe mira]

The recipe (``mira_policy.recipe``: ``mira``, ``no-multiview-negatives``, ``perspective``) decides
the model; every one of its fields can be overridden by name (``--steps 600``,
``--no-mask-table``; ``--help`` lists them) and the whole recipe is written into ``<out>/run.json``.
A recipe with a pick ensemble trains its networks one after the other in ``<out>/member-N/`` and
assembles ``<out>/last.pt`` from them. Checkpoints are written atomically every
``--checkpoint-every`` steps; the same command run again resumes where it stopped (a finished
network is not trained again). ``--init-from CKPT`` fine-tunes another run's weights (one network).
CPU by default when no GPU, CUDA when present.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mira_common.atomic_file import atomic_write
from mira_common.torch_device import torch_device
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.assemble import AssemblyRefused, assemble, read_source, write_assembled
from mira_policy.checkpoints import (
    CheckpointUnusable,
    agent_config_from_dict,
    checkpoint_digest,
    read_run_info,
    read_trained_checkpoint,
    write_run_info,
)
from mira_policy.episodes import EpisodeDirectory, load_episode, seeds_of_other_splits, surface_offset_m
from mira_policy.recipe import RECIPES, Recipe, recipe_field_types, with_input_channels
from mira_policy.training import CHECKPOINT_NAME, TrainProgress, train

# A larger median offset means the renders are wrong, not that the parts are thick: never let
# a broken fit move every answer by decimetres (the largest real one, a part seated in its
# slot above the slot floor, is ~3 cm).
MAX_SURFACE_OFFSET_M = 0.05
INIT_NAME = "init.pt"  # the copy of the --init-from checkpoint a run started from


class TrainingRefused(ValueError):
    """The run cannot start or resume as asked (the message says why)."""


@dataclass(frozen=True)
class RunOptions:
    """What a run needs besides its recipe: where, which data, and how it is checkpointed."""

    data: Path
    out: Path
    seed: int = 0
    demos: int = 0
    init_from: Path | None = None
    freeze_pick: bool = False
    checkpoint_every: int = 100
    keep_every: int = 0
    device: str = "auto"


def trained_on_other_episodes(previous: dict, source: EpisodeDirectory) -> bool:
    """Whether the run recorded in ``previous`` trained on other episodes than ``source`` holds
    (runs recorded before taught episodes existed name their episodes by seed only)."""
    if "episode_names" in previous:
        return previous["episode_names"] != source.names()
    return previous.get("episode_seeds") != source.seeds() or len(source.seeds()) != len(source)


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


def copy_initial_weights(path: Path, out: Path, config: AgentConfig) -> dict:
    """Copy the checkpoint a new run starts from into ``out`` and return what run.json records of
    it. The copy is what training loads, so the recorded digest and step are those of the weights
    used even while the source run goes on writing."""
    try:
        source = read_trained_checkpoint(path)
    except CheckpointUnusable as exc:
        raise TrainingRefused(f"--init-from {path}: {exc}") from exc
    source_config = source.config
    if source_config.transport.coarse_networks and not config.transport.coarse_networks:
        raise TrainingRefused(f"--init-from {path}: it has coarse Transport networks of its own (--coarse-networks)")
    # A run may give a trained agent coarse networks (they start as copies, training.load_checkpoint)
    # and may re-express its inputs with the same channels for the networks to adapt to.
    added = dataclasses.replace(source_config.transport, coarse_networks=config.transport.coarse_networks)
    inputs = dataclasses.replace(
        source_config.inputs,
        table_relative=config.inputs.table_relative,
        pick_relief=config.inputs.pick_relief,
        mask_table=config.inputs.mask_table,
        no_surface_rgb=config.inputs.no_surface_rgb,
    )
    if with_input_channels(dataclasses.replace(source_config, transport=added), inputs) != config:
        raise TrainingRefused(
            f"--init-from {path}: its networks are of another configuration (the --transport-* sizes, or the inputs)"
        )
    with atomic_write(out / INIT_NAME) as f:
        f.write(source.data)
    return source.record


def add_recipe_arguments(parser: argparse.ArgumentParser) -> None:
    """One option per ``Recipe`` field, named as the field, its help and choices from the field."""
    group = parser.add_argument_group("recipe fields (override the named recipe's)")
    for f, kind in zip(dataclasses.fields(Recipe), recipe_field_types().values()):
        flag = "--" + f.name.replace("_", "-")
        text = f"{f.metadata.get('help', '')} (mira: {f.default})"
        if kind is bool:
            group.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None, help=text)
        else:
            group.add_argument(flag, dest=f.name, type=kind, default=None, choices=f.metadata.get("choices"), help=text)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="train", description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset directory written by collect_demos")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint directory")
    parser.add_argument("--recipe", choices=sorted(RECIPES), default="mira", help="the named recipe (default: mira)")
    parser.add_argument("--seed", type=int, default=0, help="weights and sampling seed (ensemble members: seed+i)")
    parser.add_argument("--demos", type=int, default=0, help="use the first N episodes by seed (0: all)")
    parser.add_argument(
        "--init-from", type=Path, default=None, help="fine-tune this checkpoint's weights (one network; step 0)"
    )
    parser.add_argument(
        "--freeze-pick", action="store_true", help="with --init-from: keep its pick network and train the Transport"
    )
    parser.add_argument("--checkpoint-every", type=int, default=100)
    parser.add_argument(
        "--keep-every", type=int, default=0, help="also keep <out>/step-NNNNNN.pt every this many steps"
    )
    parser.add_argument("--device", default="auto", help="auto (CUDA when present) | cpu | cuda")
    add_recipe_arguments(parser)
    return parser


def recipe_from_args(args: argparse.Namespace) -> tuple[Recipe, dict]:
    """The named recipe with the fields given on the command line, and those fields."""
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(Recipe) if getattr(args, f.name) is not None}
    return dataclasses.replace(RECIPES[args.recipe], **overrides), overrides


def train_network(
    recipe: Recipe, options: RunOptions, out: Path, seed: int, source: EpisodeDirectory, record: dict
) -> dict:
    """Train (or resume) one network of the recipe into ``out``; its final run.json."""
    config = recipe.agent_config()
    previous = read_run_info(out / CHECKPOINT_NAME)
    if previous is not None and "recipe" in previous:
        differing = recipe_differences(Recipe.from_dict(previous["recipe"]), recipe)
        if differing:
            raise TrainingRefused(
                f"{out} was trained with another recipe ({', '.join(differing)} differ; only steps may change "
                "on resuming); choose another --out"
            )
    if previous is not None and trained_on_other_episodes(previous, source):
        raise TrainingRefused(
            f"{out} was trained on other episodes {previous.get('episode_names', previous.get('episode_seeds'))}"
        )
    if (
        previous is not None
        and "agent_config" in previous
        and agent_config_from_dict(previous["agent_config"]) != config
    ):
        raise TrainingRefused(f"{out} holds networks of another configuration; choose another --out")
    if previous is not None and previous.get("seed", seed) != seed:
        raise TrainingRefused(f"{out} was trained with seed {previous['seed']}")
    if previous is not None and previous.get("freeze_pick", False) != options.freeze_pick:
        raise TrainingRefused(
            f"{out} was trained with freeze_pick={previous.get('freeze_pick', False)}; resume it the same way "
            "or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    init_from = None
    if options.init_from is not None and (out / CHECKPOINT_NAME).is_file():
        started_from = (previous or {}).get("init_from", {}).get("checkpoint")
        if started_from != str(options.init_from):
            raise TrainingRefused(f"{out} was not started from {options.init_from} (from {started_from})")
    elif options.init_from is not None:
        init_from = copy_initial_weights(options.init_from, out, config)
    finished = previous is not None and previous.get("status") == "done" and (out / CHECKPOINT_NAME).is_file()
    if finished and previous.get("steps_done", 0) >= recipe.steps:
        print(f"train: {out} holds this network trained ({previous['steps_done']} steps); kept", flush=True)
        return previous
    info = {**record, "seed": seed, "freeze_pick": options.freeze_pick, "device": str(torch_device(options.device))}
    if init_from is not None:
        info["init_from"] = init_from
    elif previous is not None and "init_from" in previous:
        info["init_from"] = previous["init_from"]
    earlier = list((previous or {}).get("earlier_runs", []))
    if previous is not None and previous.get("command") and previous["command"] != info["command"]:
        # A resumed run continued for more steps: keep how the earlier ones were run.
        earlier.append({k: previous.get(k) for k in ("command", "recipe", "steps_done", "last_loss")})
    if previous is not None:
        info["earlier_runs"] = earlier
    wall_before_s = float((previous or {}).get("train_wall_s", 0.0))
    write_run_info(out, {**info, "status": "training", "train_wall_s": wall_before_s}, config)
    torch.manual_seed(seed)
    agent = MiraAgent(config)
    train_config = recipe.train_config(
        seed,
        checkpoint_dir=str(out),
        checkpoint_every=options.checkpoint_every,
        keep_every=options.keep_every,
        device=options.device,
        init_from=str(out / INIT_NAME) if init_from is not None else None,
        train_pick=not options.freeze_pick,
    )
    every = max(1, recipe.steps // 50)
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

    if (out / CHECKPOINT_NAME).is_file():
        print(f"train: resuming from {out / CHECKPOINT_NAME}", flush=True)
    t0 = time.monotonic()
    result = train(agent, recipe.dataset(source, config), train_config, progress)
    done = {
        **info,
        "status": "done",
        "steps_done": result.steps_done,
        "last_loss": result.last_loss,
        "train_wall_s": round(wall_before_s + time.monotonic() - t0, 1),
    }
    write_run_info(out, done, config)
    print(f"train: {result.steps_done} steps, last loss {result.last_loss:.3f}; checkpoint {result.checkpoint_path}")
    return done


def recipe_differences(before: Recipe, now: Recipe) -> list[str]:
    """The fields other than ``steps`` in which two recipes differ."""
    a, b = before.to_dict(), now.to_dict()
    return [name for name in a if name != "steps" and a[name] != b[name]]


def data_record(recipe: Recipe, options: RunOptions, source: EpisodeDirectory) -> dict:
    """What run.json records of the data: the episodes, their projection and the surface offsets."""
    if len(source) == 0:
        raise TrainingRefused(f"no complete episodes in {options.data}")
    held_out = seeds_of_other_splits(options.data, "train")
    if held_out:
        raise TrainingRefused(
            f"{options.data} holds test or validation episodes (seeds {held_out}); train on train seeds only"
        )
    offsets: dict[str, list[float]] = {"pick": [], "place": []}
    projections, tasks, fit_iterations, fit_psnr_db = set(), set(), [], []
    for path in source.paths:
        episode = load_episode(path)
        projections.update(view.projection for view in episode.views)
        tasks.add(episode.task)
        offsets["pick"].append(surface_offset_m(episode.depth_m, episode.pick, "pick"))
        offsets["place"].append(surface_offset_m(episode.depth_m, episode.place, "place"))
        if "fit_iterations" in episode.info and "fit_psnr_db" in episode.info:
            fit_iterations.append(episode.info["fit_iterations"])
            fit_psnr_db.append(episode.info["fit_psnr_db"])
    if len(projections) != 1:
        raise TrainingRefused(f"episodes mix projections {sorted(projections)}")
    if len(tasks) != 1:
        raise TrainingRefused(f"episodes mix tasks {sorted(tasks)}")
    projection = projections.pop()
    if projection != recipe.projection:
        raise TrainingRefused(
            f"the recipe trains on {recipe.projection} views and {options.data} holds {projection} ones "
            f"(collect_demos --projection {recipe.projection}, or --projection {projection})"
        )
    fits = {}
    if fit_iterations:
        fits = {"iterations_median": int(np.median(fit_iterations)), "psnr_db_median": float(np.median(fit_psnr_db))}
    return {
        "task": tasks.pop(),
        "data": str(options.data),
        "demonstration_fits": fits,
        "episodes": len(source),
        "episode_seeds": source.seeds(),
        "episode_names": source.names(),  # taught episodes have no seed
        "projection": projection,  # the policy node renders its grid the same way
        # Median rendered surface beyond the demonstrated tip at the label pixels: the policy moves its
        # poses back by these along the rays (render depth bias at picks; goal surface below the
        # released part at places).
        "surface_offsets_m": {k: clamped_offset_m(k, v) for k, v in offsets.items()},
    }


def run(recipe_name: str, recipe: Recipe, overrides: dict, options: RunOptions, command: str) -> Path:
    """Train every network of the recipe into ``options.out`` and return the checkpoint to serve."""
    if options.freeze_pick and options.init_from is None:
        raise TrainingRefused("--freeze-pick keeps trained pick weights: it needs --init-from")
    if options.init_from is not None and recipe.pick_ensemble > 1:
        raise TrainingRefused("--init-from fine-tunes one network: add --pick-ensemble 1")
    source = EpisodeDirectory(options.data, recipe.agent_config().transport.n_rotations, limit=options.demos or None)
    record = {
        "command": command,
        "recipe_name": recipe_name,
        "recipe_overrides": overrides,
        "recipe": recipe.to_dict(),
        **data_record(recipe, options, source),
    }
    previous = read_run_info(options.out / CHECKPOINT_NAME)
    previous_ensemble = ((previous or {}).get("recipe") or {}).get("pick_ensemble", 1)
    if previous is not None and previous_ensemble != recipe.pick_ensemble:
        raise TrainingRefused(f"{options.out} holds a run of {previous_ensemble} network(s); choose another --out")
    print(f"train: recipe {recipe_name} {overrides or ''}: {len(source)} episodes ({', '.join(source.names())}) "
          f"on {torch_device(options.device)}", flush=True)  # fmt: skip
    print(f"train: surface offsets at the labels {record['surface_offsets_m']} m", flush=True)
    if recipe.pick_ensemble == 1:
        train_network(recipe, options, options.out, options.seed, source, record)
        return options.out / CHECKPOINT_NAME
    members = []
    for i in range(recipe.pick_ensemble):
        out = options.out / f"member-{i + 1}"
        print(f"train: network {i + 1} of {recipe.pick_ensemble} (seed {options.seed + i}) in {out}", flush=True)
        members.append(train_network(recipe, options, out, options.seed + i, source, record))
    member_paths = [options.out / f"member-{i + 1}" / CHECKPOINT_NAME for i in range(len(members))]
    digests = [checkpoint_digest(path.read_bytes()) for path in member_paths]
    assembled = [s.get("sha256") for s in ((previous or {}).get("assembled_from") or {}).get("pick", [])]
    if previous is not None and previous.get("status") == "done" and assembled == digests:
        print(f"train: {options.out / CHECKPOINT_NAME} holds these networks assembled; kept", flush=True)
        return options.out / CHECKPOINT_NAME
    try:
        sources = [read_source(path) for path in member_paths]
        agent = assemble(sources, sources[0])
    except AssemblyRefused as exc:
        raise TrainingRefused(str(exc)) from exc
    path = write_assembled(
        options.out,
        agent,
        sources,
        sources[0],
        command,
        {
            **record,
            "status": "done",
            "seed": options.seed,
            "train_wall_s": round(sum(m["train_wall_s"] for m in members), 1),
        },
    )
    print(f"train: {recipe.pick_ensemble} networks assembled into {path}", flush=True)
    return path


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        recipe, overrides = recipe_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    options = RunOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(RunOptions)})
    try:
        run(args.recipe, recipe, overrides, options, "train " + shlex.join(argv))
    except TrainingRefused as exc:
        print(f"train: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
