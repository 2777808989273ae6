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
import io
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.checkpoints import agent_config_from_dict, checkpoint_digest, read_run_info, write_run_info
from mira_policy.training import CHECKPOINT_NAME, save_state_atomic

PICK_PREFIX = "pick_net."
EXTRA_PICK_PREFIX = "extra_pick_nets."
TRANSPORT_PREFIX = "transport."


class AssemblyRefused(ValueError):
    """The sources cannot make one agent (the message says why)."""


@dataclasses.dataclass(frozen=True)
class Source:
    path: Path
    config: AgentConfig
    weights: dict[str, torch.Tensor]
    record: dict  # what run.json keeps of it
    projection: str  # of the views it was trained on: the policy node renders its grid the same way

    def pick_networks(self) -> list[dict[str, torch.Tensor]]:
        """Each of its pick networks' weights, keyed as ``pick_net.*`` keys them."""
        nets = [{k[len(PICK_PREFIX) :]: v for k, v in self.weights.items() if k.startswith(PICK_PREFIX)}]
        for i in range(self.config.pick_ensemble - 1):
            prefix = f"{EXTRA_PICK_PREFIX}{i}."
            nets.append({k[len(prefix) :]: v for k, v in self.weights.items() if k.startswith(prefix)})
        return nets


def read_source(path: Path | str) -> Source:
    path = Path(path)
    if not path.is_file():
        raise AssemblyRefused(f"{path}: no such checkpoint")
    info = read_run_info(path)
    if info is None or "agent_config" not in info:
        raise AssemblyRefused(f"{path}: no run.json with its network sizes next to it")
    data = path.read_bytes()
    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        weights, step = state["agent"], int(state["step"])
    except Exception as exc:  # a torn or foreign file: say which
        raise AssemblyRefused(f"{path}: unreadable checkpoint ({exc})") from exc
    record = {"checkpoint": str(path), "sha256": checkpoint_digest(data), "step": step, "command": info.get("command")}
    projection = str(info.get("projection", "orthographic"))
    return Source(path, agent_config_from_dict(info["agent_config"]), weights, record, projection)


def assemble(pick_sources: Sequence[Source], transport_source: Source) -> MiraAgent:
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
        if source.projection != transport_source.projection:
            raise AssemblyRefused(
                f"{source.path}: trained on {source.projection} views, {transport_source.path} on "
                f"{transport_source.projection} ones"
            )
    nets = [net for source in pick_sources for net in source.pick_networks()]
    agent = MiraAgent(dataclasses.replace(base, pick_ensemble=len(nets)))
    agent.pick_net.load_state_dict(nets[0])
    for module, weights in zip(agent.extra_pick_nets, nets[1:]):
        module.load_state_dict(weights)
    transport = {
        k[len(TRANSPORT_PREFIX) :]: v for k, v in transport_source.weights.items() if k.startswith(TRANSPORT_PREFIX)
    }
    agent.transport.load_state_dict(transport)
    return agent.eval()


def write_assembled(
    out_dir: Path | str, agent: MiraAgent, pick_sources: Sequence[Source], transport_source: Source, command: str
) -> Path:
    """``out_dir/last.pt`` (step 0, no optimiser state: it is not trained further) and its run.json."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / CHECKPOINT_NAME
    save_state_atomic(path, {"step": 0, "agent": agent.state_dict()})
    transport_info = read_run_info(transport_source.path) or {}
    info = {
        "command": command,
        "status": "assembled",
        "assembled_from": {
            "pick": [s.record for s in pick_sources],
            "transport": transport_source.record,
        },
        # The depth offsets at the labels belong to the data and renderer the Transport's run used.
        "surface_offsets_m": transport_info.get("surface_offsets_m"),
        "projection": transport_source.projection,
        "data": transport_info.get("data"),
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
        f"({counts['pick']} parameters) from {', '.join(s.record['sha256'] for s in picks)}, "
        f"Transport from {transport.record['sha256']}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
