"""The documentation as a product: a short README, no diary in the pages or the docstrings, and no
pointer at a file that is not there. Reads files only (no ROS, no nodes).

Records (``results/``) and ``CHANGELOG.md`` are where dates and episode counts belong; they are
not checked here.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
PACKAGE_DIRS = [
    ROOT / "mira_perception",
    ROOT / "mira_policy",
    ROOT / "mira_executor",
    ROOT / "mira_sim_bridge",
    *sorted(p for p in (ROOT / "ros2_ws" / "src").iterdir() if p.is_dir()),
]
README_MAX_LINES = 250
README_MAX_CHARS = 15_000

DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
# "43/50", "12 of 14", "5 of the first 6": episodes, seeds or layouts counted (not ratios like 1/4)
COUNT_SLASH = re.compile(r"(?<![\w./#-])(\d{1,4}) ?/ ?(\d{1,4})(?![\w/])")
COUNT_OF = re.compile(r"(?<![\w.])(\d{1,4}) of (?:the )?(?:first |same |last )?(\d{1,4})\b")
MARKDOWN_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
BACKTICKED = re.compile(r"`([^`\s]+)`")
BENCH_SCRIPT = re.compile(r"python3? bench/([\w-]+)\.py")
PATH_TOKEN = re.compile(r"^[\w.\-/]+$")
# top-level entries a backticked path may start with (data/ is ignored by git, made by the user)
REPO_ROOTS = {"README.md", "CHANGELOG.md", "docs", "bench", "scripts", "results", "checkpoints", "tests", "docker"}
REPO_ROOTS |= {"ros2_ws", "env.sh", "pyproject.toml", "requirements.txt", "constraints.txt", ".ci"}
PACKAGES = {p.name for p in PACKAGE_DIRS}


def episode_counts(text: str) -> list[str]:
    """The episode-count phrases in ``text``: N/M or N of M with N <= M and M of at least 5."""
    found = []
    for pattern in (COUNT_SLASH, COUNT_OF):
        for m in pattern.finditer(text):
            n, total = int(m.group(1)), int(m.group(2))
            if n <= total and total >= 5:
                found.append(m.group(0))
    return found


def diary_hits(text: str) -> list[str]:
    return DATE.findall(text) + episode_counts(text)


def docstrings(path: Path) -> list[tuple[int, str]]:
    """(line, text) of the module's, classes' and functions' docstrings."""
    tree = ast.parse(path.read_text(), filename=str(path))
    nodes = [tree, *(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef))]
    out = []
    for node in nodes:
        text = ast.get_docstring(node, clean=False)
        if text:
            out.append((node.body[0].lineno, text))
    return out


def package_sources() -> list[Path]:
    """Every Python file of the packages, once (``ros2_ws/src`` links the top-level ones)."""
    seen: dict[Path, Path] = {}
    for folder in PACKAGE_DIRS:
        for path in sorted(folder.rglob("*.py")):
            if not any(part in {"build", "install", "log", "__pycache__"} for part in path.parts):
                seen.setdefault(path.resolve(), path)
    return sorted(seen.values())


def resolves(token: str) -> bool:
    """Whether a path as the pages write it exists: from the repository root, or inside its package
    (``mira_common/dds_profiles.py`` is ``ros2_ws/src/mira_common/mira_common/dds_profiles.py``)."""
    token = token.rstrip("/")
    if (ROOT / token).exists():
        return True
    package, _, rest = token.partition("/")
    candidates = [
        ROOT / package / package / rest,
        ROOT / "ros2_ws" / "src" / package / rest,
        ROOT / "ros2_ws" / "src" / package / package / rest,
    ]
    return any(c.exists() for c in candidates)


def is_placeholder(name: str) -> bool:
    """``NAME``, ``PATH``, ``X``: a word the reader fills in."""
    return name.isupper() or name == "..."


def is_repo_path(token: str) -> bool:
    """A backticked token that names a file or folder of this repository (not a topic, a
    placeholder such as ``bench/NAME.py`` or a pattern such as ``results/ablation-*.md``)."""
    if "/" not in token or not PATH_TOKEN.match(token) or token.startswith("/"):
        return False
    parts = [p for p in token.split("/") if p]
    if not parts or any(is_placeholder(p.split(".")[0]) for p in parts):
        return False
    return parts[0] in REPO_ROOTS or parts[0] in PACKAGES


def relative(path: Path) -> str:
    return str(path.relative_to(ROOT))


def test_readme_is_short():
    text = README.read_text()
    lines = len(text.splitlines())
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES})"
    assert len(text) <= README_MAX_CHARS, f"README.md has {len(text)} characters (at most {README_MAX_CHARS})"


@pytest.mark.parametrize("page", PAGES, ids=relative)
def test_pages_carry_no_dates_or_episode_counts(page):
    hits = [
        f"{relative(page)}:{number}: {hit}"
        for number, line in enumerate(page.read_text().splitlines(), 1)
        for hit in diary_hits(line)
    ]
    assert not hits, "dates and episode counts belong in results/ records:\n" + "\n".join(hits)


def test_docstrings_carry_no_dates_or_episode_counts():
    hits = []
    for path in package_sources():
        for first_line, text in docstrings(path):
            for offset, line in enumerate(text.splitlines()):
                hits += [f"{relative(path)}:{first_line + offset}: {hit}" for hit in diary_hits(line)]
    assert not hits, "dates and episode counts belong in results/ records, not docstrings:\n" + "\n".join(hits)


@pytest.mark.parametrize("page", PAGES, ids=relative)
def test_links_and_paths_exist(page):
    text = page.read_text()
    missing = []
    for target in MARKDOWN_LINK.findall(text):
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue  # a URL or an anchor
        path = target.split("#", 1)[0]
        if path and not (page.parent / path).exists():
            missing.append(f"link {target}")
    for token in BACKTICKED.findall(text):
        if is_repo_path(token) and not resolves(token):
            missing.append(f"path `{token}`")
    assert not missing, f"{relative(page)} points at what is not there: " + ", ".join(missing)


@pytest.mark.parametrize("page", PAGES, ids=relative)
def test_bench_commands_name_existing_scripts(page):
    named = {name for name in BENCH_SCRIPT.findall(page.read_text()) if not is_placeholder(name)}
    missing = sorted(name for name in named if not (ROOT / "bench" / f"{name}.py").is_file())
    assert not missing, f"{relative(page)} runs benchmarks that do not exist: {missing}"


def test_the_checks_catch_what_they_are_for():
    assert diary_hits("shipped 2026-12-22: 43/50 in, 12 of 14 out, 5 of the first 6")
    assert not diary_hits("a quarter (1/4) resolution, 160x320 views, ros2/rclpy#1452, seeds 1-99, 86 %")
    assert not diary_hits("~1.2 of the 2 cores, 0.5 of 16 px")
    assert is_repo_path("docs/training.md") and is_repo_path("mira_common/dds_profiles.py")
    assert not is_repo_path("/mira/kit") and not is_repo_path("bench/NAME.py")
    assert not is_repo_path("results/ablation-*.md") and not is_repo_path("lib/<pkg>/<exe>")
    assert resolves("mira_common/dds_profiles.py") and resolves("mira_policy/inputs.py")
    assert not resolves("checkpoints/candidates/ablation-nomv-2000/last.pt")


def test_the_readme_results_table_is_the_one_the_summaries_make():
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts/results_table.py"), "--check"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr


def test_the_results_chart_draws_a_bar_per_runner_and_the_papers(tmp_path):
    import subprocess
    import sys

    import cv2

    chart = tmp_path / "results.png"
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts/results_table.py"), "--chart", str(chart)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    image = cv2.imread(str(chart))
    # the benchmark runner's, the default cycle's and the paper's bar colours (BGR) are all there
    for colour in ((180, 120, 40), (60, 160, 60), (170, 170, 170)):
        assert (image == colour).all(axis=2).sum() > 500, colour
