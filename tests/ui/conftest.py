"""A real CASL server (in this process, on a free port, with a temporary database) and Debian's
Chromium driven by Playwright, shared by the UI tests of one pytest session.

Each test gets a fresh browser context (its own ``localStorage``, so its own resume token) and
uses its own profile names, so tests do not see each other's runs. Screenshots taken with the
``shot`` fixture go to ``--screenshots=DIR`` (or ``$CASL_SCREENSHOTS``) when given, else to the
test's temporary folder. The 3-D view is drawn at half resolution (``uihelpers.RENDER_DPR``;
``CASL_UI_DPR=1`` for full-resolution screenshots).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, sync_playwright
from uihelpers import RENDER_DPR, TIMEOUT_MS

from app.server import CaslApp

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture
def shot(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[[Page, str], Path]:
    """``shot(page, name)``: a PNG of the page, kept where ``--screenshots`` says."""
    folder = request.config.getoption("--screenshots", None) or os.environ.get("CASL_SCREENSHOTS")
    target = Path(folder) if folder else tmp_path
    target.mkdir(parents=True, exist_ok=True)

    def take(page: Page, name: str) -> Path:
        path = target / f"{name}.png"
        page.screenshot(path=str(path))
        return path

    return take


@pytest.fixture(scope="session")
def casl_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[CaslApp]:
    db = tmp_path_factory.mktemp("casl-ui") / "casl.db"
    app = CaslApp(port=0, db=db)
    yield app
    app.close()


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"the UI tests need Debian's chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def new_page(browser: Browser, casl_app: CaslApp) -> Iterator[Callable[[], Page]]:
    """Open the app in a new browser context (a new visitor); closed after the test."""
    contexts = []

    def make(
        width: int = 1280, height: int = 860, url: str | None = None, dpr: float = RENDER_DPR
    ) -> Page:
        context = browser.new_context(
            viewport={"width": width, "height": height}, accept_downloads=True
        )
        context.set_default_timeout(TIMEOUT_MS)
        contexts.append(context)
        page = context.new_page()
        page.goto(f"{url or casl_app.url}/?fixedDpr={dpr:g}")
        return page

    yield make
    for c in contexts:
        c.close()


@pytest.fixture
def page(new_page: Callable[[], Page]) -> Page:
    return new_page()
