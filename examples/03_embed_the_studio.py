"""Serve the studio from your own program, on your own objects, with a panel of your own.

    python examples/03_embed_the_studio.py [--objects DIR] [--port 8080] [--seconds N]

The studio is a ``Studio`` object around a viser server: build it from a ``StudioConfig``,
add anything viser offers to ``studio.server`` (here a note and a button in the side panel
of every tab), and call ``studio.stop()`` when done. ``--seconds`` stops it by itself.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import viser

from grasp_studio.studio import Studio, StudioConfig

REPO = Path(__file__).resolve().parents[1]


def main(*, objects: Path, port: int, seconds: float) -> None:
    """Serve the studio on 127.0.0.1 until Ctrl+C, or for ``seconds`` if above 0."""
    with tempfile.TemporaryDirectory(prefix="studio-labels-") as labels:
        studio = Studio(
            StudioConfig(
                objects_dir=objects,
                checkpoint_dir=REPO / "checkpoints",
                labels_dir=Path(labels),  # painted labels, autosaves, exports and uploads
                port=port,  # 0: any free port
            )
        )
        try:
            gui = studio.server.gui
            gui.add_markdown("**My lab's studio** — the objects of " + objects.name)
            hello = gui.add_button("Say hello")

            @hello.on_click
            def _(event: viser.GuiEvent) -> None:
                if event.client is not None:  # the tab whose button was pressed
                    event.client.add_notification("Hello", "from your own code")

            print(f"studio at {studio.url}", flush=True)
            deadline = time.monotonic() + seconds if seconds > 0 else float("inf")
            while time.monotonic() < deadline:
                time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))
        except KeyboardInterrupt:
            pass
        finally:
            studio.stop()
    print("studio stopped", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=Path, default=REPO / "sample_objects")
    parser.add_argument("--port", type=int, default=8080)
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after N s (0: never)")
    args = parser.parse_args()
    main(objects=args.objects, port=args.port, seconds=args.seconds)
