"""Headless Chromium for the browser tests: Debian's binary, driven by Playwright's sync API.

``scripts/test.sh`` installs Debian's ``chromium`` when it is missing; a run without it fails
(``pytest.fail``), it does not skip, so a CI machine that lost the browser is noticed.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

ARTIFACTS = Path(__file__).resolve().parents[1] / "data" / "test-artifacts" / "console"


def chromium_binary() -> str:
    """The real binary behind Debian's ``/usr/bin/chromium`` wrapper (Playwright needs it)."""
    for candidate in ("/usr/lib/chromium/chromium",):
        if Path(candidate).is_file():
            return candidate
    if shutil.which("dpkg"):
        listed = subprocess.run(["dpkg", "-L", "chromium"], capture_output=True, text=True).stdout.split()
        for path in listed:
            if path.endswith("lib/chromium/chromium") and Path(path).is_file():
                return path
    pytest.fail("Debian's chromium is not installed: scripts/test.sh installs it (apt-get install chromium)")


@contextmanager
def browser() -> Iterator[object]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        instance = playwright.chromium.launch(executable_path=chromium_binary(), headless=True)
        try:
            yield instance
        finally:
            instance.close()


def screenshot(page, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path
