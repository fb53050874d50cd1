"""Where a tab's GUI is assembled: the panels (one tab of the side bar each), their bindings
and the keyboard commands.

Each panel is a function that adds its controls to ``client.gui`` and returns them by name;
:data:`PANELS` lists them in tab order. :func:`bind_panels` connects every control to the
tab's parts (:class:`~grasp_studio.studio.view.ClientView` and its painter, label files, plan
view and playback); a callback that raises is reported in the tab, never fatal. A new panel is
a builder in :data:`PANELS` plus its bindings (or ``view.gui.tabs.add_tab`` from a module of
its own).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from grasp_studio.studio.catalogue import MAX_UPLOAD_BYTES, UPLOAD_SUFFIXES
from grasp_studio.studio.colors import SCORE_COLORMAP, colorbar_image, histogram_image
from grasp_studio.studio.painting import BRUSH_CLASSES
from grasp_studio.studio.success_view import FAN_COLOURINGS

if TYPE_CHECKING:
    from grasp_studio.studio.view import ClientView

# The studio's keyboard shortcuts (listed under Ctrl+K): the keys and modifiers they use, a
# subset of what viser's command palette takes.
Hotkey = Literal["B", "E", "G", "I", "N", "P", "Z"]
Modifier = Literal["cmd/ctrl", "cmd/ctrl+shift"]

DEFAULT_POINT_SIZE_MM = 2.0
PLANNERS = ("improved", "learned", "paper")
SHORTCUTS = """**Mouse** — drag: orbit · Shift+drag on the object: paint ·
Ctrl+Shift+drag: erase · Ctrl+drag: box select · with *Paint mode* on, a plain drag paints.

**Keys** — Ctrl+Z undo · Ctrl+Shift+Z redo · B paint mode · E graspable ↔ not graspable ·
I invert · G run grasp · Ctrl+K all commands."""


@dataclass
class Gui:
    """The GUI handles of one tab, by name (``gui.threshold``), and its tab group."""

    handles: dict[str, Any] = field(default_factory=dict)
    tabs: Any = None

    def __getattr__(self, name: str) -> Any:
        try:
            return self.handles[name]
        except KeyError:
            raise AttributeError(name) from None


def object_panel(gui: Any, view: ClientView) -> dict[str, Any]:
    """Object choice and upload, the robustness knobs, what is shown."""
    return {
        "object": gui.add_dropdown("Object", view.studio.catalogue.labels() or ["(none)"]),
        "upload": gui.add_upload_button(
            "Upload mesh / point cloud",
            mime_type=",".join(UPLOAD_SUFFIXES),
            hint=f"{' '.join(UPLOAD_SUFFIXES)}; at most {MAX_UPLOAD_BYTES // 2**20} MB",
        ),
        "density": gui.add_slider("Point density", 0.3, 1.0, 0.05, 1.0),
        "noise": gui.add_slider(
            "Noise σ (voxels)", 0.0, 1.5, 0.1, 0.0, hint="Gaussian noise on x, y, z"
        ),
        "show_mesh": gui.add_checkbox("Show mesh", True),
        "show_points": gui.add_checkbox("Show points", True),
        "show_voxels": gui.add_checkbox("Show 32³ voxel grid", False),
        "point_size": gui.add_slider("Point size (mm)", 0.5, 5.0, 0.25, DEFAULT_POINT_SIZE_MM),
        "object_info": gui.add_markdown(""),
    }


def labels_panel(gui: Any, view: ClientView) -> dict[str, Any]:
    """The brush, label edits and label files."""
    h = {
        "paint_mode": gui.add_checkbox("Paint mode (drag paints)", False),
        "brush_class": gui.add_button_group("Brush", BRUSH_CLASSES),
        "brush_size": gui.add_slider("Brush radius (px)", 2, 80, 1, 18),
        "occlusion": gui.add_checkbox("Visible surface only", True),
        "undo": gui.add_button("Undo"),
        "redo": gui.add_button("Redo"),
        "invert": gui.add_button("Invert"),
        "clear": gui.add_button("Clear"),
        "label_name": gui.add_text("Label set name", "", hint="optional; letters, digits"),
        "save": gui.add_button("Save labels"),
        "download": gui.add_button("Download labels"),
        "load_labels": gui.add_upload_button("Load labels", mime_type=".npz"),
        "restore": gui.add_button("Restore autosaved labels", visible=False),
        "export": gui.add_button("Export to dataset layout"),
        "agreement": gui.add_markdown(""),
    }
    gui.add_markdown(SHORTCUTS)
    return h


def predict_panel(gui: Any, view: ClientView) -> dict[str, Any]:
    """Network, threshold, planning knobs, what of the plan is shown, and its summary."""
    networks = view.studio.registry.available()
    h = {
        "network": gui.add_dropdown("Network", networks or ["(no checkpoint)"]),
        "threshold": gui.add_slider("Threshold", 0.05, 0.95, 0.05, 0.5),
        "show_prediction": gui.add_checkbox("Show predicted voxels", True),
        "plan_from": gui.add_dropdown(
            "Plan on",
            ("Predicted voxels", "Painted labels"),
            hint="Painted labels: what the planner does with perfect labels",
        ),
        "planner": gui.add_dropdown(
            "Planner",
            PLANNERS,
            initial_value="improved",
            hint="learned: the improved planner's checked grasps ranked by predicted success",
        ),
        "fan_colour": gui.add_dropdown(
            "Colour paths by",
            FAN_COLOURINGS,
            hint="predicted success: the learned planner's P(success), green = likely to hold",
        ),
        "clusters": gui.add_slider("Clusters m (0: size rule)", 0, 8, 1, 0),
        "show_clusters": gui.add_checkbox("Show clusters", True),
        "show_fan": gui.add_checkbox("Show path fans", True),
        "show_removed": gui.add_checkbox("Show paths removed by the table", False),
        "show_dropped": gui.add_checkbox(
            "Show dropped grasps",
            False,
            hint="Grasps the clearance check dropped: the gripper would hit the object's voxels",
        ),
        # Filled by the plan view: one checkbox per cluster's fan.
        "fans": gui.add_folder("Fans", expand_by_default=True),
        "candidate": gui.add_dropdown("Grasp candidate", ["chosen"]),
        "busy": gui.add_progress_bar(100, animated=True, visible=False),
        "plan_info": gui.add_markdown(""),
        "top_candidates": gui.add_markdown(""),
    }
    gui.add_markdown("**Path score** (low = more free space = better)")
    h["colorbar"] = gui.add_image(colorbar_image(SCORE_COLORMAP), format="png")
    h["score_range"] = gui.add_markdown("")
    h["histogram"] = gui.add_image(histogram_image(np.zeros(0), value_range=(0, 1)), format="png")
    h["timings"] = gui.add_markdown("")
    return h


def replay_panel(gui: Any, view: ClientView) -> dict[str, Any]:
    """Run a grasp or a batch of trials, and play the replay."""
    return {
        "run": gui.add_button("Run grasp", color="orange"),
        "run_batch": gui.add_button(f"Run {view.studio.config.trial_batch} trials"),
        "trial_progress": gui.add_progress_bar(0, visible=False),
        "outcome": gui.add_markdown(""),
        "play": gui.add_button("Play", disabled=True),
        "timeline": gui.add_slider("Frame", 0, 1, 1, 0, disabled=True),
        "speed": gui.add_dropdown("Speed", ("0.25×", "0.5×", "1×", "2×"), initial_value="1×"),
        "show_replay": gui.add_checkbox("Show replay", True),
        "batch": gui.add_markdown(""),
    }


# (tab title, builder), in tab order.
PANELS: list[tuple[str, Callable[[Any, ClientView], dict[str, Any]]]] = [
    ("Object", object_panel),
    ("Labels", labels_panel),
    ("Predict", predict_panel),
    ("Replay", replay_panel),
]


def build_panels(view: ClientView) -> Gui:
    """Add every panel of :data:`PANELS` to the tab's side bar, one tab each."""
    gui = view.client.gui
    result = Gui(tabs=gui.add_tab_group())
    for title, build in PANELS:
        with result.tabs.add_tab(title):
            result.handles.update(build(gui, view))
    return result


def guarded(view: ClientView, action: Callable[[], Any], what: str) -> Callable[[Any], None]:
    """A GUI callback that runs ``action`` under the tab's lock and reports what it raises."""

    def callback(_: Any) -> None:
        try:
            with view.lock:
                action()
        except Exception as error:  # shown to the user; the studio stays up
            view.report(error, what)

    return callback


def bind_panels(view: ClientView) -> None:
    """Connect the controls of :func:`build_panels` to the tab's parts."""
    g, painter, files, plan, playback = (
        view.gui,
        view.painter,
        view.label_files,
        view.plan_view,
        view.playback,
    )

    def on(handle: Any, action: Callable[[], Any], what: str) -> None:
        callback = guarded(view, action, what)
        (handle.on_click if hasattr(handle, "on_click") else handle.on_update)(callback)

    # Object.
    on(g.object, view.select_chosen, "Cannot open object")
    g.upload.on_upload(lambda e: view.guard_upload(view.upload_object, e, "Upload refused"))
    on(g.density, lambda: view.set_sampling(density=g.density.value), "Density")
    on(g.noise, lambda: view.set_sampling(noise=g.noise.value), "Noise")
    for name in ("show_mesh", "show_points", "point_size"):
        on(g.handles[name], view.draw_object_visibility, "Display")
    on(g.show_voxels, view.draw_voxel_grid, "Voxel grid")
    # Labels.
    on(g.paint_mode, painter.bind_brush, "Paint mode")
    on(g.undo, painter.undo, "Undo")
    on(g.redo, painter.redo, "Redo")
    on(g.invert, painter.invert, "Invert")
    on(g.clear, painter.clear, "Clear")
    on(g.save, files.save, "Save failed")
    on(g.download, files.download, "Download failed")
    g.load_labels.on_upload(lambda e: view.guard_upload(files.load_upload, e, "Labels refused"))
    on(g.export, files.export_dataset, "Export failed")
    on(g.restore, files.restore_autosave, "Restore failed")
    # Predict.
    on(g.network, lambda: view.set_network(g.network.value), "Network")
    on(g.threshold, lambda: view.set_knob(threshold=g.threshold.value), "Threshold")
    on(g.clusters, lambda: view.set_knob(clusters=g.clusters.value), "Clusters")
    on(g.planner, lambda: view.set_knob(planner=g.planner.value), "Planner")
    on(g.fan_colour, plan.draw, "Display")
    on(
        g.plan_from,
        lambda: view.set_knob(plan_from_labels=g.plan_from.value == "Painted labels"),
        "Plan on",
    )
    for name in ("show_prediction", "show_clusters", "show_fan", "show_removed", "show_dropped"):
        on(g.handles[name], plan.apply_visibility, "Display")
    on(g.candidate, plan.draw_picked, "Display")
    # Replay.
    on(g.run, lambda: playback.run_trials(1), "Run grasp")
    on(g.run_batch, lambda: playback.run_trials(view.studio.config.trial_batch), "Trials")
    on(g.play, playback.toggle_play, "Replay")
    on(g.timeline, lambda: playback.scrub(int(g.timeline.value)), "Replay")
    on(g.speed, playback.set_speed, "Replay")
    on(g.show_replay, playback.draw_visibility, "Replay")


def bind_commands(view: ClientView) -> None:
    """Keyboard commands (also listed under Ctrl+K)."""
    painter = view.painter
    commands: list[tuple[str, Hotkey, Modifier | None, Callable[[], object]]] = [
        ("Undo stroke", "Z", "cmd/ctrl", painter.undo),
        ("Redo stroke", "Z", "cmd/ctrl+shift", painter.redo),
        ("Toggle paint mode", "B", None, painter.toggle_paint_mode),
        ("Toggle graspable / not graspable brush", "E", None, painter.toggle_brush_class),
        ("Invert labels", "I", None, painter.invert),
        ("Run grasp", "G", None, lambda: view.playback.run_trials(1)),
    ]
    for label, key, modifier, action in commands:
        command = view.client.gui.add_command(label, hotkey=key, modifier=modifier)
        command.on_trigger(guarded(view, action, label))
