"""Headless Chromium for the page tests: Debian's ``chromium`` driven by
Playwright for Python, never a browser Playwright downloads. In CI (``CI``
set) a missing browser fails the test; elsewhere it skips."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("CCM_CHROMIUM", "/usr/bin/chromium")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _missing(why: str):
    if os.environ.get("CI"):
        pytest.fail(f"{why} (CI must have it: .ci/run installs chromium and playwright)")
    pytest.skip(why)


@contextlib.contextmanager
def page(width: int = 1400, height: int = 1000):
    """A fresh browser page; ``page.errors`` collects console errors and
    uncaught exceptions."""
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        _missing(f"no Chromium at {CHROMIUM}")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright for Python is not installed")
    with tempfile.TemporaryDirectory(prefix="ccm-chromium-") as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=FLAGS,
            viewport={"width": width, "height": height},
            offline=True,
        )
        try:
            tab = context.new_page()
            tab.errors = []
            tab.on(
                "console",
                lambda msg: tab.errors.append(msg.text) if msg.type == "error" else None,
            )
            tab.on("pageerror", lambda exc: tab.errors.append(str(exc)))
            yield tab
        finally:
            context.close()
