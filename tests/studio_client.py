"""A browser-less viser client for tests and benchmarks.

This is the one place that touches viser's private classes (as viser's own tests do): a
:class:`viser.ClientHandle` on a real server, with the camera state a browser reports in its
first message, so that every studio code path except the websocket runs unchanged.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import time
from typing import Any

import numpy as np
import viser
from viser._viser import ClientHandle
from viser.infra._async_message_buffer import AsyncMessageBuffer
from viser.infra._infra import WebsockClientConnection, _ClientHandleState

from grasp_studio.studio.selection import CameraView

# Headless Debian chromium flags (the background-networking ones stop connection attempts
# that this machine's closed network refuses); shared by the browser tests and the benchmark.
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


def launch_headless_chromium(playwright: Any, *, width: int, height: int) -> Any:
    """A headless Debian ``chromium`` context with a fresh profile (never ``playwright install``).

    Args:
        playwright: The object ``sync_playwright()`` yields.
        width: Viewport width in pixels.
        height: Viewport height in pixels.
    """
    return playwright.chromium.launch_persistent_context(
        tempfile.mkdtemp(prefix="chromium-profile-"),
        executable_path=shutil.which("chromium"),
        headless=True,
        args=CHROMIUM_ARGS,
        viewport={"width": width, "height": height},
    )


def front_camera() -> CameraView:
    """A camera 35 cm in front of (−y) an object standing at the origin."""
    return CameraView.looking_at(np.array([0.0, -0.35, 0.06]), np.array([0.0, 0.0, 0.05]))


def offline_client(
    server: viser.ViserServer, client_id: int, camera: CameraView | None = None
) -> ClientHandle:
    """Register a client without a browser on ``server`` (its messages go nowhere).

    Use ids far above the browsers' (viser numbers real connections from 0 upwards).
    """
    loop = server._event_loop
    state = _ClientHandleState(AsyncMessageBuffer(loop, persistent_messages=False), loop)
    client = ClientHandle(WebsockClientConnection(client_id, state), server)
    camera = camera or front_camera()
    client.camera._state = dataclasses.replace(
        client.camera._state,
        wxyz=camera.wxyz,
        position=camera.position,
        fov=camera.fov,
        image_width=camera.width,
        image_height=camera.height,
        look_at=np.array([0.0, 0.0, 0.05]),
        up_direction=np.array([0.0, 0.0, 1.0]),
        update_timestamp=time.time(),
    )
    server._connected_clients[client_id] = client
    return client


def remove_offline_client(server: viser.ViserServer, client_id: int) -> None:
    """Unregister a client made by :func:`offline_client`."""
    server._connected_clients.pop(client_id, None)
