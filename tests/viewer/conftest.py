"""Fixtures of the viewer tests: a small live viewer and headless Chromium (Debian's)."""

from __future__ import annotations

import os

import pytest

pytest.importorskip("aiohttp", reason="the viewer needs aiohttp: pip install lfdvr[viewer]")

CHROMIUM = os.environ.get("LFDVR_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="session")
def browser():
    """Headless Chromium driven by Playwright; skips when either is missing."""
    playwright = pytest.importorskip(
        "playwright.sync_api", reason="browser tests need playwright: pip install lfdvr[viewer]"
    )
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"browser tests need Chromium at {CHROMIUM}: run scripts/setup-browser.sh")
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1100, "height": 700})
    pg = context.new_page()
    errors = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.errors = errors
    yield pg
    context.close()


def small_viewer(**kw):
    """A viewer of an 8-step supernova: 8 views of 64x48 as a 4x2 quilt, on the CPU."""
    import lfdvr
    from lfdvr.viewer import Steps

    steps = Steps.scene("supernova", 32, 8)
    camera = lfdvr.LightFieldCamera.orbit(steps.get(0), views=(8, 1), view_size=(48, 64))
    options = dict(quilt=(4, 2), backend="cpu", playing=False)
    options.update(kw)
    return lfdvr.view(steps, camera, "fire", **options)
