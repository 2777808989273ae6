"""Where checkpoints live, what is recorded next to them, and loading an agent from one.

A training run writes ``<dir>/last.pt`` (``mira_policy.training``) and ``<dir>/run.json``: the command,
seed, data, steps, and the ``AgentConfig`` the weights belong to, so a checkpoint can be loaded
without knowing how it was trained. Default places under the repository's ignored ``data/``:
``data/demos/<task>-<distribution>/`` and ``data/checkpoints/<task>-<demos>demos/``.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import torch

from mira_common.atomic_file import atomic_write
from mira_common.data_dir import repository_root as repository_root
from mira_common.served_models import checkpoint_digest as checkpoint_digest
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.inputs import InputConfig
from mira_policy.models.fcn import FCNConfig
from mira_policy.models.pick import PickConfig
from mira_policy.models.transport import TransportConfig
from mira_policy.training import CHECKPOINT_NAME, load_checkpoint

RUN_INFO_NAME = "run.json"


def data_root() -> Path:
    """``$MIRA_ROOT/data`` (env.sh sets MIRA_ROOT), else ``./data``."""
    return repository_root() / "data"


def default_demos_dir(task: str, distribution: str = "in-distribution") -> Path:
    return data_root() / "demos" / f"{task}-{distribution}"


def shipped_checkpoint(task: str, demos: int) -> Path:
    """The checkpoint kept in the repository (``checkpoints/``), trained by the project's own command."""
    return repository_root() / "checkpoints" / f"{task}-{demos}demos" / CHECKPOINT_NAME


def resolve_checkpoint(path: str) -> str:
    """A relative checkpoint path is relative to the repository root ("" stays "": no model)."""
    if not path or Path(path).is_absolute():
        return path
    return str(repository_root() / path)


def default_checkpoint(task: str, demos: int) -> Path:
    return data_root() / "checkpoints" / f"{task}-{demos}demos" / CHECKPOINT_NAME


def agent_config_to_dict(config: AgentConfig) -> dict:
    return dataclasses.asdict(config)


def _fcn_config(d: dict) -> FCNConfig:
    d = dict(d)
    if d.get("input_channels") is not None:
        d["input_channels"] = tuple(d["input_channels"])  # JSON has lists
    return FCNConfig(**d)


def agent_config_from_dict(d: dict) -> AgentConfig:
    pick = PickConfig(_fcn_config(d["pick"]["fcn"]))
    t = dict(d["transport"])
    transport = TransportConfig(fcn=_fcn_config(t.pop("fcn")), **t)
    inputs = dict(d["inputs"])
    inputs["center_base"] = tuple(inputs["center_base"])
    inputs.setdefault("slope_channel", False)  # checkpoints from before the slope channel
    # the Transport reads only the base channels: weights trained reading the relief cannot be rebuilt
    if inputs.pop("transport_relief", False):
        raise CheckpointUnusable("trained with the Transport reading the relief, which this version no longer builds")
    rest = {k: v for k, v in d.items() if k not in ("pick", "transport", "inputs")}
    return AgentConfig(pick=pick, transport=transport, inputs=InputConfig(**inputs), **rest)


def write_json_atomic(path: Path | str, record: dict) -> Path:
    """Write ``record`` as JSON so that a reader sees the old file or the new one, never part of one."""
    path = Path(path)
    with atomic_write(path, "w") as f:
        json.dump(record, f, indent=1)
    return path


def evaluation_summary_path(
    checkpoint_path: Path | str,
    task: str,
    distribution: str,
    sha256: str,
    episodes: int,
    fallback: Path | str,
    variant: str = "",
) -> Path:
    """Where an evaluation's summary goes: beside the checkpoint
    (``evaluation-<task>-<distribution><variant>.json``, the score recorded with it; ``variant`` names
    a scene other than the task's default, e.g. ``-slot3mm``), unless the one there scores these same
    weights on more episodes (a shorter run must not replace it): then ``fallback``. A summary of
    other weights is stale."""
    recorded_path = Path(checkpoint_path).parent / f"evaluation-{task}-{distribution}{variant}.json"
    previous = json.loads(recorded_path.read_text()) if recorded_path.is_file() else {}
    recorded = previous.get("episodes", 0) if previous.get("checkpoint_sha256") == sha256 else 0
    return Path(fallback) if episodes < recorded else recorded_path


def write_run_info(checkpoint_dir: Path | str, info: dict, config: AgentConfig) -> Path:
    """Atomically (re)write ``run.json`` next to the checkpoint."""
    return write_json_atomic(
        Path(checkpoint_dir) / RUN_INFO_NAME, {**info, "agent_config": agent_config_to_dict(config)}
    )


def views_projection(info: dict) -> str:
    """The projection of a run's views, from its run.json (runs from before the switch: orthographic);
    the policy node renders its grid the same way."""
    return str(info.get("projection", "orthographic"))


def read_run_info(checkpoint_path: Path | str) -> dict | None:
    path = Path(checkpoint_path).parent / RUN_INFO_NAME
    return json.loads(path.read_text()) if path.is_file() else None


class CheckpointUnusable(ValueError):
    """A checkpoint another command cannot build on (the message says why)."""


@dataclasses.dataclass(frozen=True)
class TrainedCheckpoint:
    """A checkpoint read whole, with its run.json: what a run started from it or an assembly needs."""

    path: Path
    info: dict  # its run.json
    config: AgentConfig
    data: bytes  # the file as read: its digest is that of the weights used
    state: dict
    sha256: str  # checkpoint_digest(data)

    @property
    def record(self) -> dict:
        """What the run.json of a checkpoint made from this one records of it."""
        return {
            "checkpoint": str(self.path),
            "sha256": self.sha256,
            "step": self.step,
            "command": self.info.get("command"),
        }

    @property
    def step(self) -> int:
        return int(self.state["step"])


def read_trained_checkpoint(path: Path | str) -> TrainedCheckpoint:
    """The checkpoint at ``path`` and its run.json; ``CheckpointUnusable`` if either is missing or unreadable."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointUnusable("no such checkpoint")
    info = read_run_info(path)
    if info is None or "agent_config" not in info:
        raise CheckpointUnusable("no run.json with its network sizes next to it")
    data = path.read_bytes()
    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        int(state["step"]), state["agent"]
    except Exception as exc:  # a torn or foreign file: say so rather than fail mid-run
        raise CheckpointUnusable(f"unreadable checkpoint ({exc})") from exc
    config = agent_config_from_dict(info["agent_config"])
    return TrainedCheckpoint(path, info, config, data, state, checkpoint_digest(data))


def load_agent(checkpoint_path: Path | str, device: str | torch.device = "cpu") -> tuple[MiraAgent, int]:
    """(agent in eval mode, training step) from a checkpoint; the config comes from its run.json if any."""
    path = Path(checkpoint_path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    info = read_run_info(path)
    config = agent_config_from_dict(info["agent_config"]) if info and "agent_config" in info else AgentConfig()
    agent = MiraAgent(config).to(device)
    step = load_checkpoint(path, agent)
    agent.eval()
    return agent, step
