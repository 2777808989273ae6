"""Start ROS node processes and stop them cleanly, with no orphans (the pip stand-in for launch).

Each node runs in its own process group so that a stop reaches everything it started.
Stopping follows what works with Fast DDS here: SIGINT, wait, SIGINT again (a node that
just served large responses sometimes ignores the first), then SIGKILL of the group, then
``fastdds shm clean`` for segments a killed process left in /dev/shm.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mira_bringup.executables import resolve_executable


@dataclass
class NodeSpec:
    package: str
    executable: str
    name: str = ""  # label for logs; defaults to the executable
    arguments: list[str] = field(default_factory=list)
    parameter_files: list[Path] = field(default_factory=list)
    parameters: dict[str, object] = field(default_factory=dict)
    remappings: dict[str, str] = field(default_factory=dict)  # from -> to: topic/service names, __node

    def command(self) -> list[str]:
        cmd = [str(resolve_executable(self.package, self.executable)), *self.arguments]
        ros_args: list[str] = []
        for old, new in self.remappings.items():
            ros_args += ["-r", f"{old}:={new}"]
        for f in self.parameter_files:
            ros_args += ["--params-file", str(f)]
        for key, value in self.parameters.items():
            ros_args += ["-p", f"{key}:={_param_literal(value)}"]
        return cmd + (["--ros-args", *ros_args] if ros_args else [])


def _param_literal(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_param_literal(v) for v in value) + "]"
    if isinstance(value, str):
        return f"'{value}'"
    return repr(value)


class NodeProcess:
    """One running node; its output is prefixed with its name and kept for inspection."""

    def __init__(self, spec: NodeSpec, env: dict[str, str] | None = None, echo: bool = True) -> None:
        self.spec = spec
        self.name = spec.name or spec.executable
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._echo = echo
        self.process = subprocess.Popen(
            spec.command(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"},
            start_new_session=True,  # own process group
            text=True,
            bufsize=1,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            with self._lock:
                self.lines.append(line.rstrip("\n"))
            if self._echo:
                sys.stderr.write(f"[{self.name}] {line}")

    @property
    def output(self) -> str:
        with self._lock:
            return "\n".join(self.lines)

    def running(self) -> bool:
        return self.process.poll() is None

    def wait_for_output(self, text: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.output:
                return True
            if not self.running():
                return text in self.output
            time.sleep(0.05)
        return False

    def signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.process.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT, SIGINT again, then SIGKILL of the whole group; returns the exit code."""
        stop_nodes([self], timeout_s)
        return self.process.poll()


def stop_nodes(nodes: Sequence[NodeProcess], timeout_s: float = 5.0) -> None:
    """SIGINT, SIGINT again, then SIGKILL, to every node at once: stopping takes the slowest
    node's time, not the sum (a script killed with SIGTERM must have its nodes gone before
    whoever killed it gives up)."""
    for sig, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGINT, timeout_s / 2), (signal.SIGKILL, timeout_s)):
        running = [node for node in nodes if node.running()]
        if not running:
            break
        for node in running:
            node.signal_group(sig)
        deadline = time.monotonic() + wait_s
        for node in running:
            try:
                node.process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    for node in nodes:
        # The node may be gone while something it spawned lingers in its group.
        node.signal_group(signal.SIGKILL)
        node._reader.join(timeout=2.0)


class ProcessGroup:
    """Several node processes started together and stopped together (a context manager)."""

    def __init__(self, specs: Sequence[NodeSpec], env: dict[str, str] | None = None, echo: bool = True) -> None:
        self.specs = list(specs)
        self.env = env
        self.echo = echo
        self.nodes: dict[str, NodeProcess] = {}

    def start(self) -> ProcessGroup:
        for spec in self.specs:
            node = NodeProcess(spec, self.env, self.echo)
            self.nodes[node.name] = node
        return self

    def __getitem__(self, name: str) -> NodeProcess:
        return self.nodes[name]

    def wait_ready(self, timeout_s: float = 90.0, text: str = "ready") -> None:
        """Wait until every node has logged ``text`` (each MIRA node logs "... ready" once it
        serves); raises RuntimeError with the laggard's output otherwise."""
        deadline = time.monotonic() + timeout_s
        for name, node in self.nodes.items():
            if not node.wait_for_output(text, max(0.0, deadline - time.monotonic())):
                state = "exited" if not node.running() else f"not ready after {timeout_s:.0f} s"
                raise RuntimeError(f"{name} {state}:\n{node.output[-4000:]}")

    def failed(self) -> list[str]:
        return [name for name, node in self.nodes.items() if not node.running()]

    def restart(self, name: str) -> NodeProcess:
        """Start node ``name`` again (whatever it left behind is stopped first); the others run on."""
        old = self.nodes[name]
        stop_nodes([old])
        clean_shared_memory()  # a killed node leaves its segments behind
        node = NodeProcess(old.spec, self.env, self.echo)
        self.nodes[name] = node
        return node

    def stop(self, timeout_s: float = 5.0) -> dict[str, int | None]:
        """Every node at once (``stop_nodes``); returns their exit codes."""
        nodes = list(reversed(self.nodes.values()))
        stop_nodes(nodes, timeout_s)
        clean_shared_memory()
        return {node.name: node.process.poll() for node in nodes}

    def __enter__(self) -> ProcessGroup:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def clean_shared_memory() -> None:
    """Remove Fast DDS shared-memory segments whose owners are gone (safe while others run)."""
    fastdds = shutil.which("fastdds")
    if fastdds:
        subprocess.run([fastdds, "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
