"""Headless Chromium for the browser tests: Debian's binary, driven by Playwright's sync API.

``scripts/test.sh`` installs Debian's ``chromium`` when it is missing; a run without it fails
(``pytest.fail``), it does not skip, so a CI machine that lost the browser is noticed.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from mira_common.testing import chromium_binary

ARTIFACTS = Path(__file__).resolve().parents[1] / "data" / "test-artifacts" / "console"


@contextmanager
def browser() -> Iterator[object]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        try:
            executable = chromium_binary()
        except FileNotFoundError as exc:
            pytest.fail(str(exc))
        instance = playwright.chromium.launch(executable_path=executable, headless=True)
        try:
            yield instance
        finally:
            instance.close()


def screenshot(page, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path
