"""One command from nothing to a served model: collect, train with a recipe, write the model card.

    ros2 run mira_policy make_model --task block-insertion --demos 10 [--recipe mira] [recipe fields ...]

1. Demonstrations: ``--data`` (default ``<cell data>/demos/<task>-<N>demos``, the data directory
   being ``$MIRA_DATA_DIR`` or the repository's ``data/``) is topped up to N episodes in the
   simulated cell by ``collect_demos`` with the cell's fits (800 iterations, 120 negative views,
   the recipe's projection), which needs the perception stack running (``ros2 run mira_bringup stack
   sim-perception``); a taught or collected dataset that already holds N episodes is used as it is
   (``--no-collect`` refuses to collect).
2. ``train`` with the recipe into ``--out`` (default ``<cell data>/checkpoints/<task>-<N>demos``,
   where the console lists it); any option this command does not know is passed to ``train``
   (recipe fields, ``--device``) and checked before anything is collected.
3. ``MODEL_CARD.md`` beside the checkpoint, from its records (``mira_policy.model_card``).

Every step resumes: run the same command again after a stop, or after ``bench/evaluate.py``
has scored the checkpoint to bring its card up to date.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mira_common.data_dir import cell_data_dir
from mira_common.fit_budget import DEFAULT_FIT_ITERATIONS
from mira_policy import collect, train_cli
from mira_policy.episodes import complete_episode_dirs
from mira_policy.model_card import write_model_card
from mira_policy.recipe import RECIPES
from mira_policy.recording import DEMO_NEGATIVE_VIEWS
from mira_policy.training import CHECKPOINT_NAME


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="make_model", description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, help="a task of the sim cell's registry, or of the taught data")
    parser.add_argument("--demos", type=int, required=True, help="demonstrations to train on")
    parser.add_argument("--data", type=Path, default=None, help="dataset (default data/demos/<task>-<N>demos)")
    parser.add_argument("--out", type=Path, default=None, help="checkpoint directory (default data/checkpoints/...)")
    parser.add_argument("--recipe", choices=sorted(RECIPES), default="mira")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--distribution", default="in-distribution", help="layouts the demonstrations are drawn from")
    parser.add_argument(
        "--collect", action=argparse.BooleanOptionalAction, default=True, help="top the dataset up in the sim cell"
    )
    parser.add_argument(
        "--fit-iterations",
        type=int,
        default=DEFAULT_FIT_ITERATIONS,
        help="NeRF fit of each demonstration (default the cell's: rendered like the views the policy will see)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args, train_args = parser.parse_known_args(argv)
    if args.demos < 1:
        parser.error("--demos must be >= 1")
    name = f"{args.task}-{args.demos}demos"
    data = args.data or cell_data_dir() / "demos" / name
    out = args.out or cell_data_dir() / "checkpoints" / name
    train = ["--data", str(data), "--out", str(out), "--recipe", args.recipe, "--seed", str(args.seed)]
    train += ["--demos", str(args.demos), *train_args]
    # the recipe before any collection: a wrong option fails now, and the views are collected in
    # the projection it trains on
    train_parser = train_cli.build_parser()
    try:
        recipe, _ = train_cli.recipe_from_args(train_parser.parse_args(train))
    except ValueError as exc:
        train_parser.error(str(exc))
    have = len(complete_episode_dirs(data)) if data.is_dir() else 0
    if have < args.demos:
        if not args.collect:
            print(f"make_model: {data} holds {have} of {args.demos} demonstrations (--no-collect)", file=sys.stderr)
            return 1
        print(f"make_model: collecting {args.demos - have} more demonstrations into {data}", flush=True)
        code = collect.main([
            "collect_demos", "--task", args.task, "--distribution", args.distribution,
            "--episodes", str(args.demos), "--out", str(data),
            "--fit-iterations", str(args.fit_iterations), "--negatives", str(DEMO_NEGATIVE_VIEWS),
            "--projection", recipe.projection,
        ])  # fmt: skip
        if code != 0:
            print(f"make_model: collection stopped (exit {code}); run the command again to resume", file=sys.stderr)
            return code
    else:
        print(f"make_model: {data} holds {have} demonstrations; training on the first {args.demos}", flush=True)
    code = train_cli.main(train)
    if code != 0:
        return code
    card = write_model_card(out)
    print(f"make_model: {out / CHECKPOINT_NAME} and {card}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
