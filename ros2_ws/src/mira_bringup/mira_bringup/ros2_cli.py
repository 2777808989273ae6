"""A minimal ``ros2`` command for the pip environment: ``ros2 run <pkg> <exe> [args...]``.

On a real ROS 2 install the real CLI is used instead (env.sh only adds this one to PATH
when no ``ros2`` exists).
"""

from __future__ import annotations

import os
import sys

from mira_bringup.executables import resolve_executable

USAGE = "usage: ros2 run <package> <executable> [args ...]   (pip environment: only 'run' is available)"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 3 or args[0] != "run":
        print(USAGE, file=sys.stderr)
        return 2
    try:
        path = resolve_executable(args[1], args[2])
    except LookupError as exc:
        print(f"ros2 run: {exc}", file=sys.stderr)
        return 1
    os.execv(str(path), [str(path), *args[3:]])
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
