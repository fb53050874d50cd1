"""What the browser tests share: a studio tab in headless Chromium and a person's moves on it.

Playwright drives Debian's ``chromium`` (SwiftShader, never ``playwright install``). Under
SwiftShader on a busy 2-core machine every input event waits for a frame, and a frame can take
seconds; Playwright's actionability checks (visible, stable across two frames, hit by the
pointer) wait for several. So the tests press GUI buttons and tabs with :func:`press` (a DOM
click, or Enter on a tab) and keep real pointer events for the brush, which needs them.
"""

from __future__ import annotations

import io
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest

from grasp_studio.studio.selection import CameraView, StrokeSelector
from grasp_studio.studio.server import Studio
from grasp_studio.studio.view import ClientView
from tests.studio_client import launch_headless_chromium

# Generous: on a shared 2-core machine SwiftShader can draw below one frame a second.
PAGE_TIMEOUT_S = 240
NODE_EXISTS = "(n) => !!window.__viserMutable?.nodeRefFromName?.[n]"


def require_chromium() -> None:
    """Skip the test when Debian's chromium (or playwright) is not installed."""
    if shutil.which("chromium") is None:
        pytest.skip("Debian chromium is not installed")
    pytest.importorskip("playwright")


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``condition`` every 50 ms; fail naming ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


@contextmanager
def studio_page(studio: Studio, *, width: int, height: int) -> Iterator[tuple[Any, ClientView]]:
    """One Chromium tab on ``studio``, connected, and the studio's view of it.

    Yields:
        (the Playwright page, the tab's :class:`ClientView`).
    """
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = launch_headless_chromium(playwright, width=width, height=height)
        page = context.new_page()
        page.set_default_timeout(PAGE_TIMEOUT_S * 1000)
        known = set(studio.views)
        page.goto(studio.url)
        page.wait_for_function("() => !document.body.innerText.includes('Connecting')")
        wait_until(lambda: len(set(studio.views) - known) == 1, PAGE_TIMEOUT_S, "the tab's view")
        view = studio.views[next(iter(set(studio.views) - known))]
        try:
            yield page, view
        finally:
            context.close()


def press(page: Any, role: str, name: str) -> None:
    """Press a tab or button of the GUI panel once it is in the page, without Playwright's
    wait for two stable frames: a button gets one DOM click, a tab (which a synthetic click
    does not switch) focus and Enter."""
    element = page.get_by_role(role, name=name, exact=True)
    element.wait_for(state="attached")
    if role == "tab":
        element.press("Enter")
    else:
        element.dispatch_event("click")


def wait_for_node(page: Any, name: str) -> None:
    """Wait until the page's scene has the node ``name`` (``/object/points``, ...)."""
    page.wait_for_function(NODE_EXISTS, arg=name)


def node_exists(page: Any, name: str) -> bool:
    """Whether the page's scene has the node ``name`` now."""
    return bool(page.evaluate(NODE_EXISTS, name))


def canvas_pixels(page: Any) -> np.ndarray:
    """The 3D canvas as an (H, W, 3) uint8 array."""
    from PIL import Image

    shot = page.locator("canvas").first.screenshot()
    return np.asarray(Image.open(io.BytesIO(shot)))[..., :3]


def close_toasts(page: Any) -> None:
    """Close the notifications (SwiftShader's warning among them) so they hide nothing."""
    for button in page.locator(".mantine-Notification-root button").all():
        button.dispatch_event("click")


def to_page(view: ClientView, page: Any, pixel: np.ndarray) -> tuple[float, float]:
    """Camera pixel → page coordinates (the canvas may not start at the page origin)."""
    box = page.locator("canvas").first.bounding_box()
    camera = view.client.camera
    return (
        box["x"] + pixel[0] * box["width"] / camera.image_width,
        box["y"] + pixel[1] * box["height"] / camera.image_height,
    )


def paint_stroke(page: Any, view: ClientView, *, length_px: float = 30.0) -> int:
    """Shift+drag across the middle of the object's not-yet-graspable points, as a person
    paints; returns the labels' revision before the stroke (wait for it to grow)."""
    session = view.session
    camera = CameraView.from_viser(view.client.camera)
    selector = StrokeSelector.from_view(session.input_points, camera)
    body = np.flatnonzero(selector.selectable & ~session.input_labels)
    assert len(body) > 0, "no paintable point in view"
    x, y = to_page(view, page, np.median(selector.pixels[body], axis=0))
    revision = session.labels.revision
    page.keyboard.down("Shift")
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + length_px, y, steps=2)  # each move waits for a frame: few steps
    page.mouse.up()
    page.keyboard.up("Shift")
    return revision
