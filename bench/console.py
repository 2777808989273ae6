"""The operator console's cost: time to first image, camera latency to the browser, CPU, and its effect on a cycle.

    python bench/console.py [--pages 3] [--window-s 20] [--seed 201] [--repeats 3] [--fit-iterations N]

Brings up the simulated cell with the console (the ``sim-full`` stack) and measures, with
headless Chromium pages (Debian's, through Playwright):

- ``first_image_s``: from opening a fresh page to its first wrist-camera frame shown;
- ``frame_latency_ms``: median over the frames shown in ``--window-s`` of the time from the frame's
  stamp (the simulated camera's clock, wall time at speed 1) to the browser having loaded it;
- ``idle_cpu_percent`` and ``pages_cpu_percent``: the console process's CPU (percent of one core)
  over ``--window-s`` with no page open and with ``--pages`` pages open;
- ``cycle_slowdown_ratio``: ``--repeats`` pairs of ``/mira/kit`` cycles on the scene of test seed
  ``--seed``, one with ``--pages`` pages open and one with none (pages first in odd pairs, last in
  even ones), after a first cycle on a 50-iteration fit that warms the graph up and is not
  counted: the worst of the median ratios (pages over none) of the cycle's time, its fit's time
  per iteration and its search time (the fit is a number of iterations, so a console taking CPU
  shows as slower iterations). One pair alone moves 10-30 % with the machine's speed.

The cycles run at the cell's defaults unless a fit budget is given. Ends with a table and one JSON
line: first_image_s, frame_latency_ms, idle_cpu_percent, pages, pages_cpu_percent,
cycle_slowdown_ratio, slowdown_ratios (medians) and slowdown_ratios_per_pair, the cycles' figures
(pairs; cycle_with_pages and cycle_without_pages are the first pair's) and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import time
from pathlib import Path

import numpy as np
from bench_common import machine, private_dds_domain
from graph_evaluation import NodeProcesses, evaluator_node, exit_on_sigterm

from mira_bringup.stack import stack_with
from mira_common.fit_budget import FitBudget, add_fit_budget_arguments, fit_budget_from_arguments
from mira_common.testing import chromium_binary
from mira_policy.checkpoints import data_root

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
# Wraps the page's state handler to keep the last state, and times each camera frame's load.
FRAME_TIMING = """
() => {
  window.frameLatencies = [];
  const shown = window.render;
  window.render = (state) => { window.lastCamera = state.camera; shown(state); };
  document.getElementById("camera").addEventListener("load", () => {
    const c = window.lastCamera;
    if (c && c.stamp_s) window.frameLatencies.push(Date.now() / 1000 - c.stamp_s);
  });
}
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime + stime


def cpu_percent(pid: int, window_s: float) -> float:
    c0, t0 = cpu_seconds(pid), time.monotonic()
    time.sleep(window_s)
    return 100.0 * (cpu_seconds(pid) - c0) / (time.monotonic() - t0)


def open_page(browser, url: str):
    page = browser.new_page()
    page.goto(url)
    page.wait_for_function("document.getElementById('link').textContent === 'connected'", timeout=20_000)
    return page


def cycle_figures(record: dict) -> dict:
    times = record.get("times_s", {})
    iterations = record.get("fit_iterations") or 0
    return {
        "success": record["success"],
        "failure_reason": record.get("failure_reason", ""),
        "total_s": times.get("total"),
        "fit_s": times.get("fit"),
        "fit_iterations": iterations,
        "fit_s_per_iteration": times["fit"] / iterations if iterations and "fit" in times else None,
        "search_s": times.get("policy"),
    }


RATIO_KEYS = ("total_s", "fit_s_per_iteration", "search_s")


def median_of(values: list) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


def pair_ratios(pair: dict) -> dict:
    """Pages open over none, for each figure both cycles of the pair have."""
    a, b = pair["with_pages"], pair["without_pages"]
    return {key: round(a[key] / b[key], 3) for key in RATIO_KEYS if a.get(key) and b.get(key)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pages", type=int, default=3)
    parser.add_argument("--window-s", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=201, help="the test scene every cycle runs on")
    parser.add_argument("--repeats", type=int, default=3, help="pairs of cycles, pages open and not")
    add_fit_budget_arguments(parser, "the ratios are then those of shorter fits")
    args = parser.parse_args()
    budget = fit_budget_from_arguments(parser, args)
    if args.pages < 1 or args.repeats < 1:
        parser.error("--pages and --repeats must be at least 1")
    exit_on_sigterm()
    private_dds_domain()
    from playwright.sync_api import sync_playwright

    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    log = data_root() / "results" / f"console-{time.strftime('%Y%m%d-%H%M%S')}.nodes.log"
    processes = NodeProcesses(stack_with("sim-full", {"console_node": {"port": port}}), log)
    if not processes.start():
        return 1
    figures: dict = {}
    pairs: list[dict] = []
    with evaluator_node(processes) as node, sync_playwright() as playwright:
        console_pid = processes.group.nodes["console_node"].process.pid
        browser = playwright.chromium.launch(executable_path=chromium_binary(), headless=True)
        try:
            time.sleep(5.0)  # the graph settles after start
            figures["idle_cpu_percent"] = round(cpu_percent(console_pid, args.window_s), 1)
            t0 = time.monotonic()
            page = open_page(browser, url)
            page.wait_for_function("document.getElementById('camera').naturalWidth > 0", timeout=30_000)
            figures["first_image_s"] = round(time.monotonic() - t0, 2)
            page.evaluate(FRAME_TIMING)
            pages = [page] + [open_page(browser, url) for _ in range(args.pages - 1)]
            figures["pages_cpu_percent"] = round(cpu_percent(console_pid, args.window_s), 1)
            latencies = page.evaluate("window.frameLatencies")
            figures["frames_timed"] = len(latencies)
            figures["frame_latency_ms"] = round(1e3 * float(np.median(latencies)), 1) if latencies else None
            for p in pages:
                p.close()
            time.sleep(3.0)  # the console lets go of the state topics
            # A first cycle warms the graph up (the policy node's first search is seconds slower):
            # on a short fit and not counted, so that no measured cycle pays for it.
            node.kit_episode("block-insertion", "in-distribution", args.seed, FitBudget(iterations=50), 0, 3600.0)
            for repeat in range(args.repeats):
                pair = {}
                # Pages first, then none, then the other way round: a drift of the machine's speed
                # counts against each order alike.
                for with_pages in (True, False) if repeat % 2 == 0 else (False, True):
                    pages = [open_page(browser, url) for _ in range(args.pages)] if with_pages else []
                    record = node.kit_episode("block-insertion", "in-distribution", args.seed, budget, 0, 3600.0)
                    pair["with_pages" if with_pages else "without_pages"] = cycle_figures(record)
                    for p in pages:
                        p.close()
                    time.sleep(3.0)
                pairs.append(pair)
                print(f"pair {repeat + 1}/{args.repeats}: {pair_ratios(pair)}", flush=True)
        finally:
            browser.close()
    per_pair = [pair_ratios(pair) for pair in pairs]
    ratios = {key: median_of([r.get(key) for r in per_pair]) for key in RATIO_KEYS}
    ratios = {key: round(value, 3) for key, value in ratios.items() if value is not None}
    figures.update(
        pages=args.pages,
        cycle_slowdown_ratio=max(ratios.values()) if ratios else None,
        slowdown_ratios=ratios,
        slowdown_ratios_per_pair=per_pair,
        repeats=args.repeats,
        cycle_without_pages=pairs[0]["without_pages"],
        cycle_with_pages=pairs[0]["with_pages"],
        pairs=pairs,
        seed=args.seed,
        fit_budget={"seconds": budget.seconds, "iterations": budget.iterations},
        machine=machine(),
    )
    without = {key: median_of([p["without_pages"].get(key) for p in pairs]) for key in RATIO_KEYS}
    with_pages = {key: median_of([p["with_pages"].get(key) for p in pairs]) for key in RATIO_KEYS}
    print(f"medians over {args.repeats} pairs:")
    print(f"{'':<34}{'no page':>10}{f'{args.pages} pages':>10}{'ratio':>8}")
    for key in ("total_s", "fit_s_per_iteration", "search_s"):
        a, b = without.get(key), with_pages.get(key)
        row = f"{key:<34}{a if a is None else round(a, 3):>10}{b if b is None else round(b, 3):>10}"
        print(row + f"{ratios.get(key, '-'):>8}")
    print(f"console CPU: idle {figures['idle_cpu_percent']} %, {args.pages} pages {figures['pages_cpu_percent']} %; "
          f"first image {figures['first_image_s']} s; frame latency {figures['frame_latency_ms']} ms "
          f"({figures['frames_timed']} frames)")  # fmt: skip
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
