"""A checkpoint assembled from trained ones: a pick ensemble, or one run's pick with another's Transport.

The Transport is trained at the demonstrated pick pixel (``training.example_losses``), never at
the pick network's choice, so a pick network and a Transport trained in different runs work
together as they are. An ensemble's pick values are the mean of its networks' values
(``MiraAgent.pick_logits``): networks trained apart pick wrongly on different layouts.

    python -m mira_policy.assemble --pick-from A/last.pt --pick-from B/last.pt --transport-from A/last.pt --out DIR

writes ``DIR/last.pt`` and a ``run.json`` recording each source's path, digest, step and command.
Sources must read the same inputs with networks of the same sizes; a source that is itself an
ensemble gives all its pick networks.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from mira_policy.agent import MiraAgent
from mira_policy.checkpoints import (
    CheckpointUnusable,
    TrainedCheckpoint,
    read_trained_checkpoint,
    views_projection,
    write_run_info,
)
from mira_policy.training import CHECKPOINT_NAME, save_state_atomic

PICK_PREFIX = "pick_net."
EXTRA_PICK_PREFIX = "extra_pick_nets."
TRANSPORT_PREFIX = "transport."


class AssemblyRefused(ValueError):
    """The sources cannot make one agent (the message says why)."""


def read_source(path: Path | str) -> TrainedCheckpoint:
    try:
        return read_trained_checkpoint(path)
    except CheckpointUnusable as exc:
        raise AssemblyRefused(f"{path}: {exc}") from exc


def pick_networks(source: TrainedCheckpoint) -> list[dict[str, torch.Tensor]]:
    """Each of the source's pick networks' weights, keyed as ``pick_net.*`` keys them."""
    weights = source.state["agent"]
    prefixes = [PICK_PREFIX, *(f"{EXTRA_PICK_PREFIX}{i}." for i in range(source.config.pick_ensemble - 1))]
    return [{k[len(prefix) :]: v for k, v in weights.items() if k.startswith(prefix)} for prefix in prefixes]


def assemble(pick_sources: Sequence[TrainedCheckpoint], transport_source: TrainedCheckpoint) -> MiraAgent:
    """The agent with every pick network of ``pick_sources`` (in order) and ``transport_source``'s Transport."""
    if not pick_sources:
        raise AssemblyRefused("no pick source")
    base = transport_source.config
    for source in pick_sources:
        # One set of view inputs feeds every network: the pick networks must read it alike.
        if source.config.pick != base.pick or source.config.inputs != base.inputs:
            raise AssemblyRefused(
                f"{source.path}: its pick network or inputs differ from those of {transport_source.path}"
            )
        if views_projection(source.info) != views_projection(transport_source.info):
            raise AssemblyRefused(
                f"{source.path}: trained on {views_projection(source.info)} views, {transport_source.path} on "
                f"{views_projection(transport_source.info)} ones"
            )
    nets = [net for source in pick_sources for net in pick_networks(source)]
    agent = MiraAgent(dataclasses.replace(base, pick_ensemble=len(nets)))
    agent.pick_net.load_state_dict(nets[0])
    for module, net in zip(agent.extra_pick_nets, nets[1:]):
        module.load_state_dict(net)
    weights = transport_source.state["agent"]
    transport = {k[len(TRANSPORT_PREFIX) :]: v for k, v in weights.items() if k.startswith(TRANSPORT_PREFIX)}
    agent.transport.load_state_dict(transport)
    return agent.eval()


def write_assembled(
    out_dir: Path | str,
    agent: MiraAgent,
    pick_sources: Sequence[TrainedCheckpoint],
    transport_source: TrainedCheckpoint,
    command: str,
    record: dict | None = None,
) -> Path:
    """``out_dir/last.pt`` (step 0, no optimiser state: it is not trained further) and its run.json
    (with ``record``'s entries: what the command that assembled it adds)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / CHECKPOINT_NAME
    save_state_atomic(path, {"step": 0, "agent": agent.state_dict()})
    info = {
        "command": command,
        "status": "assembled",
        "assembled_from": {
            "pick": [s.record for s in pick_sources],
            "transport": transport_source.record,
        },
        # The depth offsets at the labels belong to the data and renderer the Transport's run used.
        "surface_offsets_m": transport_source.info.get("surface_offsets_m"),
        "projection": views_projection(transport_source.info),
        "data": transport_source.info.get("data"),
        **(record or {}),
    }
    write_run_info(out_dir, info, agent.config)
    return path


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="assemble", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--pick-from", type=Path, action="append", required=True, help="checkpoint (repeat: an ensemble)"
    )
    parser.add_argument("--transport-from", type=Path, required=True, help="checkpoint whose Transport is kept")
    parser.add_argument("--out", type=Path, required=True, help="directory for last.pt and run.json")
    args = parser.parse_args(argv)
    try:
        picks = [read_source(p) for p in args.pick_from]
        transport = read_source(args.transport_from)
        agent = assemble(picks, transport)
    except AssemblyRefused as exc:
        print(f"assemble: {exc}", file=sys.stderr)
        return 2
    path = write_assembled(args.out, agent, picks, transport, shlex.join(["assemble", *argv]))
    counts = agent.parameter_counts()
    print(
        f"assemble: {path}: {agent.config.pick_ensemble} pick network(s) "
        f"({counts['pick']} parameters) from {', '.join(s.sha256 for s in picks)}, "
        f"Transport from {transport.sha256}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
