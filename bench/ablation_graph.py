"""Success rates of several checkpoints (the paper's ablations) through the whole graph, paired:
every checkpoint acts on the same test scenes and the same NeRF fit of each.

    python bench/ablation_graph.py --distribution in-distribution --episodes 50 \
        [--arm NAME=CHECKPOINT[@PARAM=VALUE,...] ...] [--split test|validation] [--seed-offset 0] \
        [--fit-iterations 800]

An arm is a checkpoint and, after ``@``, policy-node parameters of its own (a search setting such
as ``coarse_render_factor=2``): two arms may share weights if their parameters differ.

Per seed: reset the task, capture, fit the NeRF once; then for each arm, reset the task again (a
seed is one layout: ``oracle_shift_mm`` records how far the oracle's pick moved from the first
arm's, a check of the pairing), query pick and place from that arm's policy node, run the suction
primitive and score it. Each arm has its own policy node process (``policy_node_armN``, serving
``/mira/armN/query_pick`` and ``/mira/armN/query_place``), rendering its own grid of the shared fit
(in its checkpoint's projection: a perspective ablation renders pinhole views). The NeRF fit, the
part of an episode that costs most here and the one whose noise moves single episodes, is shared,
so differences between arms come from the policies, and an arm costs about 40 s a seed on top of
the fit's ~135 s instead of a whole episode.

Every fit is saved (``/mira/save_scene``, ~3 MB, under ``--fits``, by default
``data/fits/<task>-<distribution>-fit<N>it-slot<mm>mm/``) and a seed whose fit is saved is not
captured or fitted again: its fit is loaded (``/mira/load_scene``; renders are the fit's, bit for
bit), so an arm added later, in this results file or another, acts on the fit the others acted on
and costs ~40 s a seed. Records (one JSON line per seed and arm, appended as each finishes) resume
by checkpoint content: a seed runs again only for the arms it lacks; each record keeps its fit's
``fit_id``, and seeds two arms ran on different fits (no saved fit, or ``--no-saved-fits``) are not
counted as pairs (the JSON's ``other_fit`` counts them). Arms default
to the shipped checkpoint and the paper's ablations under ``data/checkpoints/`` (``DEFAULT_ARMS``).
Ends with a table per arm, the pairs' agreement and one JSON line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import uuid
from pathlib import Path

from bench_common import default_slot_clearance_mm, machine, private_dds_domain
from graph_evaluation import (
    Laps,
    NodeProcesses,
    append_result,
    evaluator_node,
    exit_on_sigterm,
    parse_parameters,
    read_results,
    running_slot_matches,
)

from mira_bringup.stack import node_instance, stack_with
from mira_common.fit_budget import add_fit_budget_arguments, fit_budget_from_arguments
from mira_common.service_call import ServiceError, call_service, create_client
from mira_interfaces.srv import LoadScene, SaveScene
from mira_policy.checkpoints import checkpoint_digest, data_root, repository_root
from mira_policy.seeds import split_seed

# The arms by default: the shipped checkpoint and the paper's ablations, trained under data/
# (each one's command is in results/candidates/<name>/run.json; the weights are in git history).
DEFAULT_ARMS = {
    "shipped": "checkpoints/block-insertion-10demos/last.pt",
    "no-multiview-negatives": "data/checkpoints/ablation-nomv-2000/last.pt",
    "perspective": "data/checkpoints/ablation-perspective/last.pt",
}
ARCHIVE_COMMIT = "153402373f17a9ee9d38080722c464d3472fcff6"  # the last commit with the ablations' weights


@dataclasses.dataclass(frozen=True)
class Arm:
    name: str
    checkpoint: Path
    digest: str
    namespace: str  # of its policy node's services
    parameters: dict = dataclasses.field(default_factory=dict)  # its policy node's own (on top of cell.yaml)


def parse_arms(values: list[str] | None) -> list[tuple[str, Path, dict]]:
    """``NAME=CHECKPOINT[@PARAM=VALUE,...]`` arguments, or the default arms whose checkpoints exist."""
    if not values:
        root = repository_root()
        missing = [path for path in DEFAULT_ARMS.values() if not (root / path).is_file()]
        if missing:
            restore = "; ".join(
                f"git show {ARCHIVE_COMMIT}:checkpoints/candidates/{Path(p).parent.name}/last.pt > {p}" for p in missing
            )
            raise ValueError(
                f"default arms missing: {missing}. Train them (results/candidates/<name>/run.json has the "
                f"command), restore them (mkdir -p the folders, then {restore}), or name arms with --arm"
            )
        return [(name, root / path, {}) for name, path in DEFAULT_ARMS.items()]
    arms = []
    for value in values:
        name, sep, rest = value.partition("=")
        path, _, params = rest.partition("@")
        if not sep or not name or not path:
            raise ValueError(f"--arm takes NAME=CHECKPOINT[@PARAM=VALUE,...], got {value!r}")
        arms.append((name, Path(path), parse_parameters(params.split(",") if params else [])))
    if len({name for name, _, _ in arms}) != len(arms):
        raise ValueError("arm names must differ")
    return arms


def oracle_shift_mm(record: dict, first: dict | None) -> float | None:
    """How far this arm's oracle pick lies from the first arm's of the same seed (mm)."""
    a, b = record.get("oracle_T_base_tip_pick"), (first or {}).get("oracle_T_base_tip_pick")
    if a is None or b is None:
        return None
    return round(sum((a[i][3] - b[i][3]) ** 2 for i in range(3)) ** 0.5 * 1e3, 3)


def fit_key(record: dict) -> str:
    """Which NeRF fit a record's arm acted on: its ``fit_id``; records from before there was one
    carry the fit's timings and PSNR, the same for every arm of one fit."""
    if "fit_id" in record:
        return str(record["fit_id"])
    return json.dumps([record.get("fit_times_s"), record.get("fit_psnr_db")], sort_keys=True)


# A record's fields that describe its fit: kept with a saved fit, copied into records that load it.
FIT_FIELDS = ("fit_id", "fit_times_s", "fit_psnr_db", "fit_iterations")


def saved_fit_path(fits_dir: Path, seed: int) -> Path:
    return fits_dir / f"seed-{seed:04d}.scene"


def saved_fit_info(scene: dict, budget_fields: dict, slot_mm: float | None) -> dict:
    """What a saved fit keeps besides the field: the layout it shows and the fit's record fields."""
    keep = ("task", "distribution", "seed", *FIT_FIELDS)
    return {**{k: scene[k] for k in keep if k in scene}, "fit_budget": budget_fields, "slot_clearance_mm": slot_mm}


def saved_fit_mismatch(info: dict, scene: dict, budget_fields: dict, slot_mm: float | None) -> str | None:
    """Why a saved fit may not stand for this seed's (another layout, budget or slot), or None."""
    expected = {**{k: scene[k] for k in ("task", "distribution", "seed")}, "fit_budget": budget_fields,
                "slot_clearance_mm": slot_mm}  # fmt: skip
    wrong = [f"{k} {info.get(k)!r} (wanted {v!r})" for k, v in expected.items() if info.get(k) != v]
    if "fit_id" not in info:
        wrong.append("no fit_id")
    return ", ".join(wrong) or None


def paired_counts(rows: dict[str, dict[int, dict]], a: str, b: str) -> dict[str, int]:
    """On the seeds both arms ran on one fit: both succeeded, only ``a``, only ``b``, neither;
    ``other_fit``: seeds the two ran on different fits (an arm added to a results file later)."""
    seeds = sorted(set(rows[a]) & set(rows[b]))
    out = {"both": 0, f"only_{a}": 0, f"only_{b}": 0, "neither": 0, "other_fit": 0}
    for s in seeds:
        if fit_key(rows[a][s]) != fit_key(rows[b][s]):
            out["other_fit"] += 1
            continue
        sa, sb = rows[a][s]["success"], rows[b][s]["success"]
        key = "both" if sa and sb else f"only_{a}" if sa else f"only_{b}" if sb else "neither"
        out[key] += 1
    return out


def load_saved_fit(client, path: Path, scene: dict, budget_fields: dict, slot_mm: float | None) -> str | None:
    """The NeRF node's id for the fit saved at ``path`` (its record fields copied into ``scene``),
    or None (said why) when it cannot stand for this seed's fit."""
    t0 = time.monotonic()
    loaded = call_service(client, LoadScene.Request(path=str(path)), 120.0, 15.0)
    info = json.loads(loaded.info_json) if loaded.success else {}
    why = loaded.message if not loaded.success else saved_fit_mismatch(info, scene, budget_fields, slot_mm)
    if why:
        print(f"ablation_graph: fitting seed {scene['seed']} anew, the saved fit does not serve: {why}", flush=True)
        return None
    scene.update(
        {k: info[k] for k in FIT_FIELDS if k in info}, fit_file=str(path), fit_load_s=round(time.monotonic() - t0, 1)
    )
    return loaded.scene_id


def save_fit(client, scene_id: str, path: Path, info: dict) -> None:
    """Save a fit for later arms; a failed save is reported and the run goes on (nothing is lost)."""
    saved = call_service(
        client, SaveScene.Request(scene_id=scene_id, path=str(path), info_json=json.dumps(info)), 120.0
    )
    if not saved.success:
        print(f"ablation_graph: seed {info['seed']}'s fit not saved: {saved.message}", file=sys.stderr, flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block-insertion")
    parser.add_argument("--distribution", default="in-distribution", help="in-distribution | out-of-distribution")
    parser.add_argument("--demos", type=int, default=10, help="demonstrations behind the checkpoints (recorded)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed-offset", type=int, default=0, help="first seed index in --split")
    parser.add_argument("--split", choices=("test", "validation"), default="test", help="validation: to choose on")
    parser.add_argument("--arm", action="append", help="NAME=CHECKPOINT, repeated (default: shipped + ablations)")
    parser.add_argument("--results", type=Path, default=None, help="JSON lines file (default under data/results/)")
    add_fit_budget_arguments(parser, "scores then do not depend on the machine's speed")
    parser.add_argument("--grid-k", type=int, default=0, help="view grid k x k (0: the policy node's default, 11)")
    parser.add_argument("--fits", type=Path, default=None, help="saved fits (default under data/fits/)")
    parser.add_argument("--no-saved-fits", action="store_true", help="capture and fit every seed anew, save nothing")
    args = parser.parse_args()
    budget = fit_budget_from_arguments(parser, args)
    exit_on_sigterm()
    private_dds_domain()  # before any node or rclpy starts
    try:
        named = parse_arms(args.arm)
    except ValueError as exc:
        parser.error(str(exc))
    missing = [f"{name}: {path}" for name, path, _ in named if not path.is_file()]
    if missing or not named:
        print(f"ablation_graph: no checkpoint for {missing or 'any arm'}", file=sys.stderr)
        return 1
    arms = [
        Arm(name, path.resolve(), checkpoint_digest(path.read_bytes()), f"/mira/arm{i}", params)
        for i, (name, path, params) in enumerate(named)
    ]
    # records are told apart by the weights' digest and the policy node's own parameters
    if len({(arm.digest, json.dumps(arm.parameters, sort_keys=True)) for arm in arms}) != len(arms):
        print("ablation_graph: two arms have the same weights and parameters", file=sys.stderr)
        return 1
    slot_mm = default_slot_clearance_mm() if args.task == "block-insertion" else None
    budget_tag = f"-fit{budget.iterations}it" if budget.iterations else ""
    split_tag = "" if args.split == "test" else f"-{args.split}"
    results_path = args.results or (
        data_root() / "results" / f"ablation_graph-{args.task}-{args.distribution}{budget_tag}{split_tag}.jsonl"
    )
    slot_tag = f"-slot{slot_mm:g}mm" if slot_mm is not None else ""
    fits_name = f"{args.task}-{args.distribution}{budget_tag}{slot_tag}{split_tag}"
    fits_dir = (args.fits or data_root() / "fits" / fits_name).resolve()
    budget_fields = dataclasses.asdict(budget)
    seeds = [split_seed(args.split, args.seed_offset + i) for i in range(args.episodes)]
    done = {
        arm.name: read_results(results_path, arm.digest, slot_mm, budget, policy_parameters=arm.parameters)
        for arm in arms
    }

    # The bridge, capture and NeRF nodes once; a policy node per arm, each with its checkpoint.
    base = stack_with("sim-full", {}, without=("executor_node", "policy_node", "teach_node", "console_node"))
    (policy,) = stack_with(
        "sim-full",
        {},
        without=("sim_bridge", "capture_node", "nerf_node", "executor_node", "teach_node", "console_node"),
    )
    specs = base + [
        node_instance(
            dataclasses.replace(
                policy, parameters={**arm.parameters, "checkpoint": str(arm.checkpoint), "task": args.task}
            ),
            f"policy_node_arm{i}",
            {"/mira/query_pick": f"{arm.namespace}/query_pick", "/mira/query_place": f"{arm.namespace}/query_place"},
        )
        for i, arm in enumerate(arms)
    ]
    processes = NodeProcesses(specs, results_path.with_suffix(".nodes.log"))
    todo = [s for s in seeds if any(s not in done[arm.name] for arm in arms)]
    if todo and not processes.start():
        return 1
    with evaluator_node(processes) as node:
        if todo and not running_slot_matches(node, slot_mm):
            return 1
        policies = {arm.name: node.policy_clients(arm.namespace) for arm in arms}
        save = create_client(node, SaveScene, "/mira/save_scene")
        load = create_client(node, LoadScene, "/mira/load_scene")
        for n, seed in enumerate(todo, 1):
            t0 = time.monotonic()
            scene: dict = {"task": args.task, "distribution": args.distribution, "seed": seed, "success": False}
            path = saved_fit_path(fits_dir, seed)
            scene_id = None
            try:
                if not args.no_saved_fits and path.is_file():
                    scene_id = load_saved_fit(load, path, scene, budget_fields, slot_mm)
                if scene_id is None:
                    scene.update(fit_id=uuid.uuid4().hex[:12])
                    scene_id = node.fit_scene(scene, Laps(scene.setdefault("fit_times_s", {})), budget)
                    if scene_id is not None and not args.no_saved_fits:
                        save_fit(save, scene_id, path, saved_fit_info(scene, budget_fields, slot_mm))
            except (ServiceError, TimeoutError) as exc:
                scene.update(stage="graph", message=str(exc))
            # The layout check compares with an arm that ran this seed before, if one did (a saved fit).
            earlier = (done[a.name].get(seed, {}) for a in arms)
            records, first = [], next((r for r in earlier if "oracle_T_base_tip_pick" in r), None)
            for arm in arms:
                if seed in done[arm.name]:
                    continue
                record = dict(scene)  # the fit's fields; each arm times its own stages
                t_arm = time.monotonic()
                if scene_id is not None:
                    try:
                        laps = Laps(record.setdefault("times_s", {}))
                        if node.reset_task(record):
                            laps("reset")
                            record = node.act(record, laps, scene_id, args.grid_k, policies[arm.name])
                    except (ServiceError, TimeoutError) as exc:
                        record.update(success=False, stage="graph", message=str(exc))
                record.update(
                    arm=arm.name,
                    checkpoint=str(arm.checkpoint),
                    checkpoint_sha256=arm.digest,
                    policy_parameters=arm.parameters,
                    split=args.split,
                    demos=args.demos,
                    slot_clearance_mm=slot_mm,
                    fit_budget=dataclasses.asdict(budget),
                    oracle_shift_mm=oracle_shift_mm(record, first),
                    arm_wall_s=round(time.monotonic() - t_arm, 1),
                )
                first = first or (record if "oracle_T_base_tip_pick" in record else None)
                records.append(record)
            restarted = processes.mend(seed, records)
            for record in records:
                record["seed_wall_s"] = round(time.monotonic() - t0, 1)
                append_result(results_path, record)
                done[record["arm"]][seed] = record
            verdicts = ", ".join(
                f"{r['arm']} {'SUCCESS' if r['success'] else 'FAILURE at ' + str(r.get('stage'))}" for r in records
            )
            print(f"[{n}/{len(todo)}] seed {seed}: {verdicts} ({time.monotonic() - t0:.0f} s)", flush=True)
            if not restarted:
                return 1

    rows = {arm.name: {s: done[arm.name][s] for s in seeds if s in done[arm.name]} for arm in arms}
    print("\n| arm | checkpoint sha | episodes | successes | rate |")
    print("|---|---|---|---|---|")
    figures = {}
    for arm in arms:
        got = rows[arm.name]
        wins = sum(r["success"] for r in got.values())
        rate = round(wins / len(got), 4) if got else None
        figures[arm.name] = {"checkpoint_sha256": arm.digest, "policy_parameters": arm.parameters,
                             "episodes": len(got), "successes": wins, "success_rate": rate}  # fmt: skip
        print(f"| {arm.name} | {arm.digest} | {len(got)} | {wins} | {rate} |")
    print("\nper seed (1 seated, 0 not, - not run):")
    print("| seed | " + " | ".join(arm.name for arm in arms) + " |")
    print("|---|" + "---|" * len(arms))
    for s in seeds:
        cells = [str(int(rows[a.name][s]["success"])) if s in rows[a.name] else "-" for a in arms]
        print(f"| {s} | " + " | ".join(cells) + " |")
    pairs = {f"{arms[0].name}/{arm.name}": paired_counts(rows, arms[0].name, arm.name) for arm in arms[1:]}
    shifts = [r["oracle_shift_mm"] for got in rows.values() for r in got.values() if r.get("oracle_shift_mm")]
    summary = {
        "bench": "ablation_graph",
        "task": args.task,
        "distribution": args.distribution,
        "demos": args.demos,
        "split": args.split,
        "seeds": seeds,
        "episodes": len(seeds),
        "arms": figures,
        "pairs": pairs,
        "max_oracle_shift_mm": max(shifts, default=0.0),
        "fit_iterations": args.fit_iterations,
        "fit_seconds": args.fit_seconds,
        "slot_clearance_mm": slot_mm,
        "machine": machine(),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("ablation_graph: interrupted; rerun the same command to resume", file=sys.stderr)
        sys.exit(130)
