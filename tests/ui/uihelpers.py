"""Helpers of the UI tests: finding viser's controls, opening profiles, waiting."""

from __future__ import annotations

import itertools
import os
import re
import time
from collections.abc import Callable
from urllib.parse import parse_qs, urlparse

from playwright.sync_api import Locator, Page, expect

from app.server import CaslApp
from app.session import Session
from app.tabstate import Mode

TIMEOUT_MS = 30_000

# The 3-D view is drawn at this fraction of the window's resolution (viser's ``fixedDpr``) unless a
# test asks for full resolution. Headless Chromium draws WebGL in software, one core's worth: at
# full resolution a browser test spent most of its time waiting for frames (tests/ui/
# test_app_floor.py: 83 s at 1, 71 s at 0.5 on a quiet machine; 175 s and 100 s under load).
# The tests of where the floor is framed take full resolution: the app frames it from the canvas
# size the browser reports, in the drawing's pixels. ``CASL_UI_DPR=1`` for full-resolution
# screenshots everywhere.
RENDER_DPR = float(os.environ.get("CASL_UI_DPR", "0.5"))

_names = itertools.count(1)


def unique(prefix: str) -> str:
    return f"{prefix} {next(_names)}"


def field(page: Page, label: str) -> Locator:
    """The input next to a viser label (``get_by_label`` does not find them)."""
    lab = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$"))
    return page.locator(".mantine-Flex-root", has=lab).locator("input").first


def row(page: Page, label: str) -> Locator:
    """The row of a labelled control (to click a button of a button group inside it)."""
    lab = page.locator("label, p").filter(has_text=re.compile(f"^{re.escape(label)}$"))
    return page.locator(".mantine-Flex-root", has=lab).first


def open_profile(page: Page, name: str, pin: str | None = None) -> None:
    page.get_by_role("button", name="Open profile").wait_for()
    field(page, "Profile name").fill(name)
    if pin is not None:
        field(page, "PIN").fill(pin)
    page.get_by_role("button", name="Open profile").click()


def expect_text(page: Page, text: str | re.Pattern[str], timeout: float = TIMEOUT_MS) -> None:
    expect(page.get_by_text(text).first).to_be_visible(timeout=timeout)


def session_of(app: CaslApp, profile: str, timeout: float = 10.0) -> Session:
    """The server-side session of the (one) tab that opened ``profile``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with app._lock:
            found = [
                s for s in app.sessions.values() if s.hub is not None and s.hub.name == profile
            ]
        if found:
            return found[-1]
        time.sleep(0.05)
    raise AssertionError(f"no session has profile {profile!r} open")


def wait_for(predicate: Callable[[], bool], timeout: float = 10.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def hold(
    page: Page,
    button: str,
    until: Callable[[], bool],
    timeout: float = 20.0,
    what: str = "the drive to get there",
) -> None:
    """Press a pad button with the mouse until ``until()`` holds (or ``timeout`` s), then release
    it: the test waits on what the chair did, not on a fixed time."""
    target = page.get_by_role("button", name=button, exact=True)
    target.scroll_into_view_if_needed()  # the panel may have scrolled (to the Files folder, say)
    box = target.bounding_box()
    assert box is not None
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    try:
        wait_for(until, timeout=timeout, what=what)
    finally:
        page.mouse.up()


def ticks_pass(app: CaslApp, n: int) -> None:
    """Wait until the app's 50 Hz tick has run ``n`` more times (the app's clock, not ours)."""
    start = app.ticks
    wait_for(lambda: app.ticks >= start + n, what=f"{n} ticks")


def open_folder(page: Page, name: str, probe: str) -> None:
    """Expand a collapsed GUI folder unless the control labelled ``probe`` in it is visible."""
    target = page.get_by_text(probe, exact=True).first
    if not target.is_visible():
        page.get_by_text(name, exact=True).first.click()
    expect(target).to_be_visible()


def choose(page: Page, label: str, option: str) -> None:
    """Pick ``option`` in the dropdown labelled ``label``."""
    field(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()


def wait_for_world(session: Session, world: str) -> None:
    """Wait for the tab to be in ``world`` and idle: a world switch chosen in the browser done."""
    wait_for(
        lambda: session.world.name == world and session.state.mode is Mode.IDLE,
        what="the world switch",
    )


def load_examples(page: Page) -> None:
    """Press *Load example runs* and wait for the 12 runs and their model. The app says at once
    that it took the press ("Driving 12 example runs", under the button), so a press that never
    reached the server is told apart from runs that take long to drive and store.

    A press can be lost in viser's browser client: every input of the panel sends through one
    50 ms throttle that keeps only its latest message (``makeThrottledMessageSender`` in viser's
    ``client/src/WebsocketUtils.ts``, used by ``GuiComponentContextProvider``), so a message sent
    within 50 ms after a press can replace it. It happened once in 46 browser tests (issue 31).
    So with no acknowledgement the button is pressed once more, and a second press with none
    fails; a press the server did take makes the button grey while it drives, so a second press
    then does nothing."""
    open_folder(page, "Files", "Load example runs")
    button = page.get_by_role("button", name="Load example runs")
    button.click()
    took = page.get_by_text(re.compile(r"^(Driving|Loaded) 12 example runs")).first
    try:
        expect(took).to_be_visible(timeout=TIMEOUT_MS)
    except AssertionError:
        button.click()  # the first press never reached the server (docstring)
        expect(took, "the app never said it took either press").to_be_visible(timeout=TIMEOUT_MS)
    loaded = page.get_by_text(re.compile(r"Runs: 12 ")).first
    expect(loaded).to_be_visible(timeout=3 * TIMEOUT_MS)
    expect_text(page, re.compile(r"model: fit \d+ in"), timeout=2 * TIMEOUT_MS)


def screen_point(
    page: Page, session: Session, xyz: tuple[float, float, float]
) -> tuple[float, float]:
    """Where a world point appears in the tab's viewport [CSS px], from the camera the browser
    reported (OpenCV convention: +z forward, +y down; vertical field of view ``fov``), in the
    drawing's pixels: ``fixedDpr`` of a CSS pixel each (the page's address says, see new_page)."""
    import numpy as np
    import viser.transforms as tf

    cam = session.client.camera
    rotation = tf.SO3(np.asarray(cam.wxyz)).as_matrix()
    p = rotation.T @ (np.asarray(xyz, dtype=float) - np.asarray(cam.position))
    dpr = page_dpr(page)
    width, height = cam.image_width / dpr, cam.image_height / dpr
    focal = (height / 2) / np.tan(cam.fov / 2)
    return (
        float(width / 2 + focal * p[0] / p[2]),
        float(height / 2 + focal * p[1] / p[2]),
    )


def page_dpr(page: Page) -> float:
    """The resolution the page draws its 3-D view at (its address's ``fixedDpr``, else 1)."""
    query = parse_qs(urlparse(page.url).query)
    return float(query.get("fixedDpr", ["1"])[0])


def start_recording(page: Page, app: CaslApp, prefix: str) -> tuple[str, Session]:
    """Open a new profile, start a run from the first start pose and wait until it records;
    returns the profile's name and the tab's server-side session."""
    name = unique(prefix)
    open_profile(page, name)
    expect_text(page, re.compile(r"Runs: 0 "))
    session = session_of(app, name)
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    return name, session


def drive_a_little(page: Page, session: Session, seconds: float = 0.3) -> None:
    """Hold *Forward* until the run's clock has passed ``seconds``."""
    hold(
        page,
        "Forward",
        lambda: session.state.sim is not None and session.state.sim.t > seconds,
        what="the chair to drive",
    )
