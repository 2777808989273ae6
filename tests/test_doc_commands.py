"""Every command block of the README and the docs pages runs as written, or is of a kind this
machine cannot run (a real ROS install, the real cell, another machine) and is checked as far as
it can be: the files it names exist.

Commands that would start nodes or long jobs are not run; what is run is each entry point's and
each benchmark's ``--help``, and every option a command passes must be one its ``--help`` lists.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from itertools import pairwise
from pathlib import Path

import pytest

from mira_bringup.executables import resolve_executable

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# Executables that start a node: never run here; their parameter files must exist.
NODES = {
    "sim_bridge",
    "capture_node",
    "nerf_node",
    "policy_node",
    "executor_node",
    "teach_node",
    "console_node",
    "ur_io_adapter",
}
# What a test cannot run on this machine, and why (checked for the files it names).
NOT_HERE = {
    "ros2 launch": "needs a real ROS 2 install (launch is not on PyPI)",
    "ros2 action": "needs the ros2 CLI of a real ROS 2 install",
    "ros2 service": "needs the ros2 CLI of a real ROS 2 install",
    "docker compose": "needs Docker",
    "ROBOT_IP=<controller IP> docker compose": "needs Docker and the real cell's robot",
    "ssh": "another machine",
    "cd ros2_ws && colcon build": "a real ROS 2 install's build (scripts/setup.sh is this machine's)",
    ". ./env.sh": "sets up the shell, nothing to run",
    "scripts/demo.sh": "the main job: minutes of CPU (run from a fresh clone before a release)",
    "scripts/test.sh": "this test suite itself",
}


@dataclass(frozen=True)
class Command:
    page: str
    line: int
    text: str


def command_blocks(page: Path) -> list[Command]:
    """Indented (4 spaces, after a blank line) and fenced (``sh``/``bash``/plain) blocks, one
    command per line with backslash continuations joined, comments dropped."""
    lines = page.read_text().splitlines()
    out: list[Command] = []
    fence: str | None = None
    pending, start = "", 0
    in_indented = False
    for i, line in enumerate(lines, 1):
        if line.startswith("```"):
            fence = None if fence is not None else line[3:].strip()
            continue
        if fence is not None:
            body = line if fence in ("", "sh", "bash", "console") else None
        else:
            if not line.strip():
                in_indented = False
                continue
            starts = line.startswith("    ") and (i == 1 or not lines[i - 2].strip() or in_indented)
            in_indented = starts
            body = line[4:] if starts else None
        if body is None:
            continue
        if not pending:
            start = i
        pending += body.strip()
        if pending.endswith("\\"):
            pending = pending[:-1] + " "
            continue
        text = re.sub(r"\s+#.*$", "", pending).strip()
        if text:
            out.append(Command(str(page.relative_to(ROOT)), start, text))
        pending = ""
    return out


COMMANDS = [c for page in PAGES for c in command_blocks(page)]


@cache
def help_text(argv: tuple[str, ...]) -> str:
    done = subprocess.run([*argv, "--help"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, f"{' '.join(argv)} --help failed: {done.stderr[-2000:]}"
    return done.stdout


def options(args: list[str]) -> list[str]:
    return [a.split("=", 1)[0] for a in args if a.startswith("--") and a != "--ros-args"]


def check(command: Command) -> None:
    text = command.text
    for prefix in NOT_HERE:
        if text.startswith(prefix):
            for token in shlex.split(text):
                if token.startswith(("docker/", "scripts/", "ros2_ws/")):
                    assert (ROOT / token).exists(), f"names {token}, which is not there"
            return
    words = shlex.split(text)
    if words[:2] == ["ros2", "run"]:
        package, executable, args = words[2], words[3], words[4:]
        path = resolve_executable(package, executable)
        if executable in NODES:
            assert args[:1] == ["--ros-args"], "a node takes ROS arguments only"
            for flag, value in pairwise(args):
                if flag == "--params-file":
                    assert (ROOT / value).is_file(), f"no parameter file {value}"
            return
        # a leading word is a subcommand or a positional argument: the help then is its own
        leading = args[:1] if args and not args[0].startswith("-") else []
        listed = help_text((str(path), *leading))
    elif words[:1] == ["python"] and words[1].startswith("bench/"):
        script, args = ROOT / words[1], words[2:]
        assert script.is_file(), f"no benchmark {words[1]}"
        listed = help_text((sys.executable, str(script)))
    else:
        pytest.fail(f"a command of no known kind: add it to NOT_HERE with the reason, or teach this test: {text}")
    unknown = [flag for flag in options(args) if flag not in listed]
    assert not unknown, f"options its --help does not list: {unknown}"


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: f"{c.page}:{c.line}")
def test_every_documented_command_runs_or_says_why_not(command):
    check(command)


def test_the_pages_have_commands_and_the_check_catches_a_wrong_one():
    assert len(COMMANDS) > 20
    assert any(c.text.startswith("ros2 run mira_executor kit_once") for c in COMMANDS)
    with pytest.raises(AssertionError, match="--no-such-flag"):
        check(Command("x", 1, "ros2 run mira_executor kit_once --no-such-flag"))
    check(Command("x", 1, "ros2 run mira_policy teach record --scene s --dataset d --task t --by b --pick 1,2,3,4"))
    with pytest.raises(AssertionError, match="--fit-iterations"):  # an option of another subcommand
        check(Command("x", 1, "ros2 run mira_policy teach record --fit-iterations 100"))
    with pytest.raises(AssertionError, match="no benchmark"):
        check(Command("x", 1, "python bench/no_such_bench.py --episodes 1"))
    with pytest.raises(pytest.fail.Exception):
        check(Command("x", 1, "rm -rf data"))
