"""Speed targets of Teach and the folder workflow (issue 20), as medians.

1. **Paint during Teach**: one brush drag ``update`` event (labels changed, colours sent),
   server side, while the studio fine-tunes the shipped network in the background
   (target ≤ 100 ms), and the same without Teach running, for comparison.
2. **Next object**: the Folder tab's Next → the next object drawn in the tab, its labels
   loaded (target ≤ 1 s); the prediction follows on a worker.

The folder is a copy of ``sample_objects`` in a temporary directory (so labels are written
beside the objects, as in a user's folder). Run from the repository root::

    python scripts/bench_teach.py [--strokes 10] [--steps 20] [--json J]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

# The offline viser client lives with the tests (it uses viser's private classes).
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from grasp_studio.studio.selection import CameraView, StrokeSelector
from grasp_studio.studio.server import Studio, StudioConfig
from grasp_studio.studio.view import ClientView
from tests.studio_client import offline_client, remove_offline_client

REPO = Path(__file__).resolve().parents[1]
OFFLINE_ID = 10_000  # far above the ids viser gives real browser tabs


def summary(samples_ms: list[float]) -> dict[str, float]:
    """Median, 90th percentile, maximum and count of a list of milliseconds."""
    return {
        "median_ms": round(statistics.median(samples_ms), 2),
        "p90_ms": round(float(np.percentile(samples_ms, 90)), 2),
        "max_ms": round(max(samples_ms), 2),
        "n": len(samples_ms),
    }


def stroke_updates(view: ClientView, strokes: int) -> list[float]:
    """Milliseconds of each ``update`` event of ``strokes`` strokes across the object."""
    session = view.session
    camera = CameraView.from_viser(view.client.camera)
    selector = StrokeSelector.from_view(session.input_points, camera)
    centre = np.median(selector.pixels[selector.selectable], axis=0) / (
        camera.width,
        camera.height,
    )
    samples = []
    for stroke in range(strokes):
        value = stroke % 2 == 0  # alternate so every stroke changes labels
        begin = (float(centre[0]) - 0.05, float(centre[1]))
        view.painter.brush_event("start", begin, begin, view=camera, value=value)
        for step in range(1, 11):
            end = (begin[0] + 0.01 * step, begin[1])
            tick = time.perf_counter()
            view.painter.brush_event("update", begin, end)
            samples.append((time.perf_counter() - tick) * 1e3)
        view.painter.brush_event("end", begin, end)
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--strokes", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20, help="Next presses timed")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-teach-"))
    objects = work / "objects"
    shutil.copytree(REPO / "sample_objects", objects)
    studio = Studio(
        StudioConfig(
            objects_dir=objects,
            checkpoint_dir=REPO / "checkpoints",
            labels_dir=work / "labels",
            port=0,
            read_only_dirs=(),
        )
    )
    report: dict[str, object] = {"network": studio.registry.available()[:1]}
    view = ClientView(studio, offline_client(studio.server, OFFLINE_ID))
    try:
        view.start()
        time.sleep(3.0)  # the warm-up (network load, first K-means)
        report["paint_idle"] = summary(stroke_updates(view, args.strokes))
        # Teach runs its steps for as long as the strokes take.
        view.teacher.config = dataclasses.replace(
            view.teacher.config, steps=1_000_000, max_seconds=0.0
        )
        job = view.teacher.teach()
        while job.running and (job.progress is None or job.progress.phase != "training"):
            time.sleep(0.1)
        report["paint_during_teach"] = summary(stroke_updates(view, args.strokes))
        report["teach_steps_meanwhile"] = 0 if job.progress is None else job.progress.step
        report["teach_still_running"] = job.running
        job.cancel()
        job.wait(600)
        samples = []
        for press in range(args.steps):
            view.session.labels.apply(np.arange(press % 7, 200, 7), True)  # saved on Next
            tick = time.perf_counter()
            view.folder.step(1 if press < args.steps // 2 else -1)
            samples.append((time.perf_counter() - tick) * 1e3)
        report["next_object"] = summary(samples)
        with open("/proc/loadavg") as handle:
            report["load_average_1_5_15_min"] = [float(v) for v in handle.read().split()[:3]]
    finally:
        view.close()
        remove_offline_client(studio.server, OFFLINE_ID)
        studio.stop()
        shutil.rmtree(work, ignore_errors=True)
    text = json.dumps(report, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
