"""``grasp-studio app`` (and bare ``grasp-studio``): serve the browser studio."""

from __future__ import annotations

import ipaddress
import sys
import time
from pathlib import Path
from typing import Annotated

import tyro

from grasp_studio.resources import CHECKPOINT_DIR, SAMPLE_OBJECTS


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (127.0.0.0/8, ::1 or localhost)."""
    if host.lower() in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name or an address of another interface


def app(
    *,
    objects: Path = SAMPLE_OBJECTS,
    checkpoint: Annotated[
        Path | None,
        tyro.conf.arg(metavar="PATH", help_behavior_hint="(default: CHECKPOINTS/resunet)"),
    ] = None,
    checkpoints: Path = CHECKPOINT_DIR,
    labels_dir: Annotated[
        Path | None,
        tyro.conf.arg(
            metavar="PATH", help_behavior_hint="(default: ~/.local/share/grasp_studio/labels)"
        ),
    ] = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    points: int = 20_000,
) -> None:
    """Serve the studio in the browser: paint labels, predict, plan and replay grasps.

    Args:
        objects: Folder of objects to offer (meshes, point clouds, label files).
        checkpoint: Res-U-Net checkpoint to use.
        checkpoints: Folder with resunet / unet / encdec .safetensors (for the network menu).
        labels_dir: Where labels of read-only objects, autosaves, exports and uploads go.
        host: Interface to bind; 127.0.0.1 keeps the studio on this machine. The studio has
            no authentication: on any other interface, whoever reaches the port can read and
            overwrite labels (a warning says so).
        port: TCP port (the next free one is taken if busy; 0: any free port).
        points: Points sampled per mesh for painting.
    """
    from grasp_studio.checkpoints import load_checkpoint
    from grasp_studio.errors import GraspStudioError
    from grasp_studio.studio import Studio, StudioConfig

    if not objects.is_dir():
        raise GraspStudioError(f"{objects}: not a folder of objects")
    if checkpoints.exists() and not checkpoints.is_dir():
        raise GraspStudioError(f"--checkpoints {checkpoints}: not a folder")
    if labels_dir is not None and labels_dir.exists() and not labels_dir.is_dir():
        raise GraspStudioError(f"--labels-dir {labels_dir}: is a file, not a folder")
    if points < 1000:
        raise GraspStudioError(f"--points must be at least 1000, got {points}")
    if checkpoint is not None:
        # Loaded once here: a truncated or foreign file is refused before serving, not when a
        # tab first asks for a prediction.
        load_checkpoint(checkpoint)
    if not is_loopback(host):
        print(
            f"warning: --host {host} serves the studio beyond this machine, and it has no "
            f"authentication: anyone who reaches port {port} can read and overwrite labels",
            file=sys.stderr,
            flush=True,
        )
    studio = Studio(
        StudioConfig(
            objects_dir=objects,
            checkpoint_dir=checkpoints,
            checkpoint=checkpoint,
            labels_dir=labels_dir,
            host=host,
            port=port,
            point_count=points,
        )
    )
    print(f"grasp studio: {studio.url}  (Ctrl+C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        studio.stop()
