"""Speed targets of the browser studio, as medians over repeated measurements.

1. **Paint**: one brush drag event → labels changed and the point colours sent, server side,
   for a 30 000-point object (target ≤ 100 ms). The stroke's ``start`` event also projects the
   points and runs the occlusion test once; ``update`` events reuse that.
2. **Refresh**: a label or knob change → new prediction / plan drawn (fan, clusters, overlay,
   gripper) (target ≤ 250 ms): threshold and cluster count (same grid: cached prediction),
   a stroke with "plan on painted labels", density and network (the network runs).
3. **Browser refresh**: the same with headless Chromium on this machine, end to end: from the
   change to the new fan drawn in the page (the plan's nodes replaced in the page's scene,
   then two animation frames). A label edit is a Shift+drag stroke in the page ("plan on
   painted labels"), timed from the mouse release; knob changes are set on the tab's GUI
   handles (the callback a browser's GUI message runs). Browser and server clocks are one
   machine's wall clock.
4. **First prediction**: a new tab's first plan right after the studio started (which warms
   the chain before serving), server side (target ≤ 300 ms).
5. **Page load**: headless Chromium ``goto`` → the first object's points exist in the page's
   scene (target ≤ 3 s), plus the server's share of it (building the tab's view).

Run from the repository root, niced (the machine is shared)::

    nice -n 10 python scripts/bench_studio.py [--repeats 15] [--only paint,refresh,browser]
        [--checkpoint PATH] [--json J]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

# The offline viser client lives with the tests (it uses viser's private classes).
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from grasp_studio.studio.selection import CameraView, StrokeSelector
from grasp_studio.studio.server import Studio, StudioConfig
from grasp_studio.studio.view import ClientView
from tests.studio_client import (
    launch_headless_chromium,
    offline_client,
    remove_offline_client,
)

REPO = Path(__file__).resolve().parents[1]


def summary(samples_ms: list[float]) -> dict[str, float]:
    """Median, 90th percentile and count of a list of milliseconds."""
    return {
        "median_ms": round(statistics.median(samples_ms), 2),
        "p90_ms": round(float(np.percentile(samples_ms, 90)), 2),
        "n": len(samples_ms),
    }


OFFLINE_IDS = 10_000  # far above the ids viser gives real browser tabs


def new_view(studio: Studio, client_id: int) -> tuple[ClientView, float]:
    """A tab on an offline client, and the server time to build and show its first object."""
    tick = time.perf_counter()
    view = ClientView(studio, offline_client(studio.server, OFFLINE_IDS + client_id))
    view.start()
    return view, (time.perf_counter() - tick) * 1e3


def drop_view(studio: Studio, view: ClientView) -> None:
    """Close an offline tab and unregister its client."""
    view.close()
    remove_offline_client(studio.server, view.client.client_id)


def bench_first(studio: Studio) -> dict[str, object]:
    """The first prediction after start: a new tab's first plan, server side (the studio warmed
    its chain before serving)."""
    tick = time.perf_counter()
    view, _ = new_view(studio, 0)
    if not view.wait_applied(view.session.generation, 120):
        raise RuntimeError("no first result within 120 s")
    total = (time.perf_counter() - tick) * 1e3
    result = view.session.result
    drop_view(studio, view)
    return {
        "tab_to_first_plan_ms": round(total, 2),
        "pipeline_timings_ms": None if result is None else dict(result.timings),
    }


def bench_paint(studio: Studio, repeats: int) -> dict[str, object]:
    """Strokes across the visible body of each sample category's first object."""
    view, _ = new_view(studio, 1)
    starts, updates, points = [], [], []
    for entry in studio.catalogue.entries()[:: max(1, len(studio.catalogue) // 5)][:5]:
        view.select_entry(entry)
        session = view.session
        points.append(len(session.input_points))
        camera = CameraView.from_viser(view.client.camera)
        selector = StrokeSelector.from_view(session.input_points, camera)
        centre = np.median(selector.pixels[selector.selectable], axis=0) / (
            camera.width,
            camera.height,
        )
        for stroke in range(repeats):
            value = stroke % 2 == 0  # alternate so every stroke changes labels
            begin = (float(centre[0]) - 0.05, float(centre[1]))
            tick = time.perf_counter()
            view.painter.brush_event("start", begin, begin, view=camera, value=value)
            starts.append((time.perf_counter() - tick) * 1e3)
            for step in range(1, 11):
                end = (begin[0] + 0.01 * step, begin[1])
                tick = time.perf_counter()
                view.painter.brush_event("update", begin, end)
                updates.append((time.perf_counter() - tick) * 1e3)
            view.painter.brush_event("end", begin, end)
    drop_view(studio, view)
    return {"points": points, "stroke_start": summary(starts), "stroke_update": summary(updates)}


def timed_refresh(view: ClientView, change: Callable[[], None]) -> float:
    """Milliseconds from a change to its result being drawn."""
    generation = view.session.generation
    tick = time.perf_counter()
    change()
    if view.session.generation == generation:
        raise RuntimeError("the change did not request a refresh")
    if not view.wait_applied(view.session.generation, 120):
        raise RuntimeError("no result within 120 s")
    return (time.perf_counter() - tick) * 1e3


def bench_refresh(studio: Studio, repeats: int) -> dict[str, object]:
    """Each knob, alternated so every change is a real change."""
    view, _ = new_view(studio, 2)
    view.wait_applied(view.session.generation, 120)
    gui = view.gui
    predictor = studio.registry.get(view.session.network)
    results: dict[str, object] = {}
    samples: dict[str, list[float]] = {
        k: [] for k in ("threshold", "clusters", "label_stroke", "density", "network")
    }
    networks = studio.registry.available()
    for k in range(repeats):
        samples["threshold"].append(
            timed_refresh(view, lambda k=k: setattr(gui.threshold, "value", (0.45, 0.5)[k % 2]))
        )
        samples["clusters"].append(
            timed_refresh(view, lambda k=k: setattr(gui.clusters, "value", (2, 0)[k % 2]))
        )
    gui.plan_from.value = "Painted labels"
    view.wait_applied(view.session.generation, 120)
    camera = CameraView.from_viser(view.client.camera)
    for k in range(repeats):
        view.painter.brush_event("start", (0.45, 0.5), (0.45, 0.5), view=camera, value=k % 2 == 0)
        view.painter.brush_event("update", (0.45, 0.5), (0.5, 0.5))
        samples["label_stroke"].append(
            timed_refresh(view, lambda: view.painter.brush_event("end", (0.45, 0.5), (0.5, 0.5)))
        )
    gui.plan_from.value = "Predicted voxels"
    view.wait_applied(view.session.generation, 120)
    for k in range(repeats):
        predictor.clear()  # a new density is a new grid: the network runs
        samples["density"].append(
            timed_refresh(view, lambda k=k: setattr(gui.density, "value", (0.9, 1.0)[k % 2]))
        )
    if len(networks) > 1:
        for k in range(repeats):
            for name in networks:
                studio.registry.get(name).clear()
            target = networks[(k + 1) % len(networks)]
            samples["network"].append(timed_refresh(view, lambda t=target: view.set_network(t)))
    for name, values in samples.items():
        if values:
            results[name] = summary(values)
    stages = view.session.result.timings
    results["last_pipeline_timings_ms"] = {k: round(v, 1) for k, v in stages.items()}
    drop_view(studio, view)
    return results


# Waits (without blocking the page) until the node ``name`` is replaced in the page's scene
# tree (a new message for it: the three.js object, and so its uuid, is reused when a node of
# the same name is added again), then two animation frames (the frame that draws it has been
# rendered), and stores the wall-clock time.
WATCH_NODE = """(name) => {
    window.__benchDrawn = null;
    window.__benchInTree = null;
    const tree = window.__viserSceneTree;
    const previous = tree.getState()[name]?.message;
    const check = () => {
        const node = tree.getState()[name];
        if (node && node.message !== previous) {
            window.__benchInTree = Date.now();
            requestAnimationFrame(() => requestAnimationFrame(() => {
                window.__benchDrawn = Date.now();
            }));
        } else {
            setTimeout(check, 1);
        }
    };
    check();
}"""
# Added after every fan of a plan: its replacement means the whole new plan is in the page.
PLAN_NODE = "/plan/axis"
# The page's frame interval with nothing changing: what one redraw of the scene costs there.
IDLE_FRAMES = """(count) => new Promise((resolve) => {
    const stamps = [];
    const step = (now) => {
        stamps.push(now);
        if (stamps.length > count) resolve(stamps.slice(1).map((t, i) => t - stamps[i]));
        else requestAnimationFrame(step);
    };
    requestAnimationFrame(step);
})"""


def page_refresh_ms(page: object, change: Callable[[], None]) -> tuple[float, float]:
    """Milliseconds from ``change()`` to the new plan in the page's scene tree, and to it drawn
    (two animation frames later)."""
    page.evaluate(WATCH_NODE, PLAN_NODE)
    start = time.time() * 1e3
    change()
    page.wait_for_function("() => window.__benchDrawn !== null")
    in_tree, drawn = page.evaluate("() => [window.__benchInTree, window.__benchDrawn]")
    print(f"  in the scene tree {in_tree - start:.0f} ms, drawn {drawn - start:.0f} ms",
          file=sys.stderr, flush=True)  # fmt: skip
    return float(in_tree) - start, float(drawn) - start


def bench_browser(studio: Studio, repeats: int) -> dict[str, object]:
    """A label stroke and knob changes → the new fan drawn in headless Chromium."""
    from playwright.sync_api import sync_playwright

    changes = ("label_stroke", "threshold", "clusters")
    samples: dict[str, list[tuple[float, float]]] = {k: [] for k in changes}
    with sync_playwright() as playwright:
        context = launch_headless_chromium(playwright, width=1280, height=800)
        page = context.new_page()
        # Generous: on a loaded 2-core machine SwiftShader can draw below one frame a second.
        page.set_default_timeout(600_000)
        page.goto(studio.url, wait_until="commit")
        page.wait_for_function("() => !document.body.innerText.includes('Connecting')")
        deadline = time.monotonic() + 600
        while not studio.views and time.monotonic() < deadline:
            time.sleep(0.05)
        view = next(iter(studio.views.values()))
        view.wait_applied(view.session.generation, 120)
        page.wait_for_function(f"() => !!window.__viserMutable?.nodeRefFromName?.['{PLAN_NODE}']")
        gui = view.gui
        idle_frames_ms = page.evaluate(IDLE_FRAMES, 20)
        for k in range(repeats):
            samples["threshold"].append(
                page_refresh_ms(
                    page, lambda k=k: setattr(gui.threshold, "value", (0.45, 0.5)[k % 2])
                )
            )
            samples["clusters"].append(
                page_refresh_ms(page, lambda k=k: setattr(gui.clusters, "value", (2, 0)[k % 2]))
            )
        with view.lock:
            gui.plan_from.value = "Painted labels"
        view.wait_applied(view.session.generation, 120)
        time.sleep(0.5)
        # A stroke across the visible, unpainted body, alternately painting and erasing it.
        session = view.session
        camera = CameraView.from_viser(view.client.camera)
        selector = StrokeSelector.from_view(session.input_points, camera)
        body = np.flatnonzero(selector.selectable & ~session.input_labels)
        pixel = np.median(selector.pixels[body], axis=0)
        box = page.locator("canvas").first.bounding_box()
        x = box["x"] + pixel[0] * box["width"] / camera.width
        y = box["y"] + pixel[1] * box["height"] / camera.height
        for k in range(repeats):
            gui.brush_class.value = ("Graspable", "Not graspable")[k % 2]
            revision = session.labels.revision
            page.keyboard.down("Shift")
            page.mouse.move(x - 15, y)
            page.mouse.down()
            page.mouse.move(x + 15, y, steps=2)
            samples["label_stroke"].append(page_refresh_ms(page, page.mouse.up))
            page.keyboard.up("Shift")
            if session.labels.revision == revision:
                raise RuntimeError("the stroke changed no label")
        context.close()
    timings = view.session.result.timings
    return {
        **{name: summary([drawn for _, drawn in values]) for name, values in samples.items()},
        "in_scene_tree": {
            name: summary([in_tree for in_tree, _ in values]) for name, values in samples.items()
        },
        "idle_frame": summary(idle_frames_ms),
        "points": len(view.session.input_points),
        "last_pipeline_timings_ms": {k: round(v, 1) for k, v in timings.items()},
    }


def bench_page_load(studio: Studio, repeats: int) -> dict[str, object]:
    """Fresh pages in one headless Chromium: goto → first object's points in the scene."""
    from playwright.sync_api import sync_playwright

    server_ms = []
    for k in range(repeats):
        view, milliseconds = new_view(studio, 100 + k)
        server_ms.append(milliseconds)
        view.wait_applied(view.session.generation, 120)  # not competing with the pages
        drop_view(studio, view)
    loads, connected = [], []
    with sync_playwright() as playwright:
        context = launch_headless_chromium(playwright, width=1280, height=800)
        for _ in range(repeats):
            page = context.new_page()
            tick = time.perf_counter()
            page.goto(studio.url, timeout=180_000)
            page.wait_for_function(
                "() => !document.body.innerText.includes('Connecting')", timeout=180_000
            )
            connected.append((time.perf_counter() - tick) * 1e3)
            page.wait_for_function(
                "(n) => !!window.__viserMutable?.nodeRefFromName?.[n]",
                arg="/object/points",
                timeout=180_000,
            )
            loads.append((time.perf_counter() - tick) * 1e3)
            page.close()
        context.close()
    return {
        "goto_to_connected": summary(connected),
        "goto_to_object_points": summary(loads),
        "server_view_build": summary(server_ms),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--page-loads", type=int, default=5)
    parser.add_argument(
        "--only",
        default="paint,refresh,browser,page_load",
        help="comma-separated sections to run",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="Res-U-Net checkpoint to use (default: checkpoints/resunet.safetensors)",
    )
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    labels = Path(tempfile.mkdtemp(prefix="bench-studio-"))
    start = time.perf_counter()
    studio = Studio(
        StudioConfig(
            objects_dir=REPO / "sample_objects",
            checkpoint_dir=REPO / "checkpoints",
            checkpoint=args.checkpoint,
            labels_dir=labels / "labels",
            port=0,
            point_count=30_000,
        )
    )
    start_ms = (time.perf_counter() - start) * 1e3
    primary = studio.registry.checkpoints["Res-U-Net"]
    report: dict[str, object] = {
        "studio_start_ms": round(start_ms, 2),
        "first": bench_first(studio),
        "networks": studio.registry.available(),
        "checkpoint": str(primary),
        "architecture": studio.registry.get("Res-U-Net").architecture,
    }
    available = {
        "paint": (bench_paint, args.repeats),
        "refresh": (bench_refresh, args.repeats),
        "browser": (bench_browser, args.repeats),
        "page_load": (bench_page_load, args.page_loads),
    }
    sections = [(name, *available[name]) for name in args.only.split(",")]
    try:
        for name, bench, repeats in sections:
            report[name] = bench(studio, repeats)
            print(f"{name}: {json.dumps(report[name])}", flush=True)
        with open("/proc/loadavg") as handle:
            report["load_average_1_5_15_min"] = [float(v) for v in handle.read().split()[:3]]
    finally:
        studio.stop()
        shutil.rmtree(labels, ignore_errors=True)
    text = json.dumps(report, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
