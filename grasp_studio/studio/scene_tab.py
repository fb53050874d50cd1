"""The Scene tab: a cluttered table built from the catalogue, its segments and the grasp picked.

*Build scene* drops (pile) or stands (packed) N catalogue objects on the table
(:mod:`grasp_studio.simulation.clutter_scene`) and makes the first decision of a clearing
round: the scene cloud in one colour per segment, each planned segment's graspable points and
its fan of approach paths, the grasp picked and why. *Run clearing* runs the whole round
(:func:`~grasp_studio.simulation.clutter_round.run_round`) and plays it back with a timeline,
one grasp after another, through the trials' replay cursor
(:class:`~grasp_studio.studio.replay_cursor.ReplayCursor`).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.studio import StudioError
from grasp_studio.studio.drawing import draw_gripper, set_finger_opening, set_pose
from grasp_studio.studio.panels import guarded
from grasp_studio.studio.playback import PLAYBACK_HZ, STATIC_NODES
from grasp_studio.studio.replay_cursor import ReplayCursor
from grasp_studio.studio.runner import LatestOnlyRunner

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject
    from grasp_studio.studio.view import ClientView

ROOT = "/clutter"
# Segment colours (tab10), cycled; -1 (table, noise) is drawn grey.
SEGMENT_COLORS = np.array(
    [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ],
    dtype=np.uint8,
)
GRASPABLE_COLOR = (255, 210, 0)


def segment_colors(labels: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colour of each point's segment (grey for -1)."""
    labels = np.asarray(labels, dtype=np.int64)
    colors = SEGMENT_COLORS[np.maximum(labels, 0) % len(SEGMENT_COLORS)].copy()
    colors[labels < 0] = (200, 200, 200)
    return colors


def decision_text(decision: Any) -> str:
    """Markdown: every segment planned, and the pick with its reason."""
    rows = []
    for option in decision.options:
        if option.grasp is not None:
            state = f"grasp, clearance {option.clearance * 100:.1f} cm"
        else:
            state = option.reason or "no grasp"
        rejected = sum(option.rejected.values())
        extra = f", {rejected} path(s) hit the scene" if rejected else ""
        rows.append(f"- segment {option.segment}: {option.n_points} points, {state}{extra}")
    return f"**{decision.why}**  \n" + "\n".join(rows)


class ScenePanel:
    """The Scene tab of one browser tab.

    Args:
        view: The tab.
    """

    def __init__(self, view: ClientView) -> None:
        self.view = view
        self.runner = LatestOnlyRunner(view.studio.executor)
        self.cursor: ReplayCursor | None = None
        self.nodes: dict[str, Any] = {}
        self.preview: Any = None
        self.result: Any = None
        self.thread: threading.Thread | None = None
        self.summary = ""
        gui = view.client.gui
        with view.gui.tabs.add_tab("Scene"):
            handles: dict[str, Any] = {
                "scene_layout": gui.add_dropdown(
                    "Layout", ["pile", "packed"], initial_value="pile"
                ),
                "scene_count": gui.add_slider("Objects", 2, 10, 1, 5),
                "scene_seed": gui.add_number("Scene seed", 0, min=0, step=1),
                "scene_build": gui.add_button("Build scene", color="orange"),
                "scene_run": gui.add_button("Run clearing"),
                "scene_show": gui.add_checkbox("Show scene", True),
                "scene_timeline": gui.add_slider("Round", 0, 1, 1, 0, disabled=True),
                "scene_play": gui.add_button("Play", disabled=True),
                "scene_info": gui.add_markdown(""),
            }
        view.gui.handles.update(handles)
        handles["scene_build"].on_click(guarded(view, self.build, "Build scene failed"))
        handles["scene_run"].on_click(guarded(view, self.run_clearing, "Clearing failed"))
        handles["scene_play"].on_click(guarded(view, self.toggle_play, "Play"))
        handles["scene_show"].on_update(guarded(view, self.draw_visibility, "Show scene"))
        handles["scene_timeline"].on_update(
            guarded(view, lambda: self.seek(int(view.gui.scene_timeline.value)), "Timeline")
        )

    # --- settings --------------------------------------------------------------------------

    def _config(self, *, record_replay: bool) -> Any:
        from grasp_studio.simulation import ClutterConfig, SceneConfig, clutter_trial_config

        g = self.view.gui
        return ClutterConfig(
            scene=SceneConfig(layout=g.scene_layout.value, n_objects=int(g.scene_count.value)),
            trial=clutter_trial_config(
                table_z=self.view.studio.config.table_z, record_replay=record_replay
            ),
        )

    def scene_objects(self, count: int, seed: int) -> list[GraspObject]:
        """``count`` catalogue objects with a mesh, drawn by the scene seed."""
        catalogue = self.view.studio.catalogue
        entries = catalogue.entries()
        rng = np.random.default_rng(seed)
        objects: list[GraspObject] = []
        for index in rng.permutation(len(entries)):
            obj = catalogue.object_for(entries[int(index)])
            if obj.mesh is not None:
                objects.append(obj)
            if len(objects) == count:
                break
        if not objects:
            raise StudioError("the catalogue has no object with a mesh to build a scene of")
        return objects

    def _predictor(self) -> Any:
        session, studio = self.view.session, self.view.studio
        if session.network not in studio.registry.available():
            raise StudioError(f"no checkpoint for {session.network}")
        return studio.registry.get(session.network)

    # --- build and decide ------------------------------------------------------------------

    def build(self) -> None:
        """Build the scene and draw its first decision, off the loop."""
        from grasp_studio.simulation import preview_scene

        g = self.view.gui
        seed, count = int(g.scene_seed.value), int(g.scene_count.value)
        predictor, config = self._predictor(), self._config(record_replay=False)
        g.scene_build.disabled = g.scene_run.disabled = True
        g.scene_info.content = "Building the scene…"

        def job() -> Any:
            objects = self.scene_objects(count, seed)
            return preview_scene(objects, predictor, seed=seed, config=config)

        def done(preview: Any) -> None:
            with self.view.lock:
                self.preview = preview
                self.draw_preview(preview)
                g.scene_build.disabled = g.scene_run.disabled = False

        def failed(error: Exception) -> None:
            g.scene_build.disabled = g.scene_run.disabled = False
            self.view.report(error, "Build scene failed")

        self.runner.submit(job, done, failed)

    def draw_preview(self, preview: Any) -> None:
        """The placed objects, the segments, each planned segment's part and fan, the pick."""
        scene = self.view.client.scene
        scene.remove_by_name(ROOT)
        scene.add_frame(ROOT, show_axes=False)
        self._stop_replay()
        decision = preview.decision
        for k, (obj, pose) in enumerate(zip(preview.objects, preview.poses, strict=True)):
            frame = scene.add_frame(f"{ROOT}/objects/{k}", show_axes=False)
            set_pose(frame, pose)
            scene.add_mesh_simple(
                f"{ROOT}/objects/{k}/mesh",
                obj.mesh.vertices,
                obj.mesh.faces,
                color=(170, 170, 175),
                opacity=0.35,
            )
        keep = decision.labels >= 0
        if keep.any():
            scene.add_point_cloud(
                f"{ROOT}/segments",
                decision.points[keep],
                segment_colors(decision.labels[keep]),
                point_size=0.002,
            )
        for option in decision.options:
            pipeline = option.pipeline
            if pipeline is None or not len(pipeline.graspable_points):
                continue
            scene.add_point_cloud(
                f"{ROOT}/graspable/{option.segment}",
                pipeline.graspable_points,
                GRASPABLE_COLOR,
                point_size=0.003,
            )
            plan = pipeline.plan
            if plan is not None:
                self._draw_fan(f"{ROOT}/fans/{option.segment}", plan)
        if decision.grasp is not None:
            grasp = decision.grasp
            draw_gripper(scene, f"{ROOT}/pick", grasp.width, pose=grasp.pose(), color=(40, 200, 90))
        self.view.gui.scene_info.content = decision_text(decision)
        self.draw_visibility()

    def _draw_fan(self, name: str, plan: Any) -> None:
        """Each candidate's feasible paths, drawn 6 cm long towards the candidate."""
        feasible = np.argwhere(plan.feasible)
        if not len(feasible):
            return
        centres = plan.centroids[feasible[:, 0]]
        starts = centres - 0.06 * plan.approach_directions[feasible[:, 1]]
        segments = np.stack([starts, centres], axis=1)
        self.view.client.scene.add_line_segments(
            name, segments, (90, 90, 220), thickness=1.0, thickness_units="screen"
        )

    # --- the whole round -------------------------------------------------------------------

    def run_clearing(self) -> None:
        """Run the whole round off the loop, then play it back."""
        from grasp_studio.simulation import run_round

        g = self.view.gui
        seed, count = int(g.scene_seed.value), int(g.scene_count.value)
        predictor, config = self._predictor(), self._config(record_replay=True)
        g.scene_build.disabled = g.scene_run.disabled = True
        g.scene_info.content = "Clearing the table in PyBullet…"

        def job() -> Any:
            objects = self.scene_objects(count, seed)
            return run_round(objects, predictor, seed=seed, config=config, keep_decisions=True)

        def done(result: Any) -> None:
            with self.view.lock:
                self.result = result
                self.show_round(result)
                g.scene_build.disabled = g.scene_run.disabled = False

        def failed(error: Exception) -> None:
            g.scene_build.disabled = g.scene_run.disabled = False
            self.view.report(error, "Clearing failed")

        self.runner.submit(job, done, failed)

    def show_round(self, result: Any) -> None:
        """Draw the round's objects and gripper and start playing its replay."""
        scene = self.view.client.scene
        scene.remove_by_name(ROOT)
        scene.add_frame(ROOT, show_axes=False)
        replay = result.replay
        self.nodes = {"objects": []}
        for k, obj in enumerate(result.objects):
            frame = scene.add_frame(f"{ROOT}/replay/{k}", show_axes=False)
            r, g_, b = (int(c) for c in SEGMENT_COLORS[k % len(SEGMENT_COLORS)])
            scene.add_mesh_simple(
                f"{ROOT}/replay/{k}/mesh", obj.mesh.vertices, obj.mesh.faces, color=(r, g_, b)
            )
            self.nodes["objects"].append(frame)
        self.nodes["gripper"] = draw_gripper(scene, f"{ROOT}/replay/gripper", 0.08)
        self.cursor = ReplayCursor(replay)
        g = self.view.gui
        g.scene_timeline.max = max(len(replay) - 1, 1)
        g.scene_timeline.disabled = g.scene_play.disabled = False
        ok = sum(a.success for a in result.attempts)
        self.summary = (
            f"**{result.n_removed} of {result.n_objects} objects cleared**, {ok} of "
            f"{len(result.attempts)} grasps held · round ended: {result.end}"
        )
        self.draw_visibility()
        self.seek(0)
        self.cursor.play()
        g.scene_play.label = "Pause"
        if self.thread is None:
            self.thread = threading.Thread(target=self._loop, daemon=True, name="scene-playback")
            self.thread.start()

    def _stop_replay(self) -> None:
        self.cursor = None
        self.nodes = {}
        g = self.view.gui
        g.scene_timeline.disabled = g.scene_play.disabled = True
        g.scene_play.label = "Play"

    def attempt_index(self) -> int:
        """Which attempt the cursor is in (-1 before the first)."""
        if self.cursor is None:
            return -1
        starts = self.cursor.replay.attempt_starts()
        return int(np.searchsorted(starts, self.cursor.time + 1e-9, side="right")) - 1

    def seek(self, frame: int) -> None:
        """Show replay frame ``frame``."""
        if self.cursor is None:
            return
        if self.cursor.frame != frame or not self.cursor.playing:
            self.cursor.seek_frame(frame)
        self.draw_frame()

    def draw_frame(self) -> None:
        """Pose every object and the gripper at the cursor's frame; say which grasp it is."""
        cursor = self.cursor
        if cursor is None or not self.nodes:
            return
        poses = cursor.object_pose()
        with self.view.client.atomic():
            for frame, pose in zip(self.nodes["objects"], poses, strict=True):
                frame.visible = bool(np.isfinite(pose).all())
                if frame.visible:
                    set_pose(frame, pose)
            gripper = self.nodes["gripper"]
            pose = cursor.gripper_pose()
            gripper["frame"].visible = pose is not None
            if pose is not None:
                set_pose(gripper["frame"], pose)
                set_finger_opening(gripper, cursor.finger_opening())
        g = self.view.gui
        if int(g.scene_timeline.value) != cursor.frame:
            g.scene_timeline.value = cursor.frame
        index = self.attempt_index()
        attempts = cursor.replay.attempts
        line = ""
        if 0 <= index < len(attempts):
            attempt = attempts[index]
            outcome = "held" if attempt["success"] else attempt["failure_mode"]
            line = f"  \ngrasp {index + 1} of {len(attempts)}: {attempt['target']} → {outcome}"
            line += f"  \n{attempt['why']}"
        g.scene_info.content = f"{self.summary}  \nt = {cursor.time:.2f} s · {cursor.phase()}{line}"

    def toggle_play(self) -> None:
        """Play / pause the round."""
        if self.cursor is None:
            return
        if self.cursor.playing:
            self.cursor.playing = False
        else:
            self.cursor.play()
        self.view.gui.scene_play.label = "Pause" if self.cursor.playing else "Play"

    def draw_visibility(self) -> None:
        """While the scene is shown, the single object's nodes step aside."""
        showing = bool(self.view.gui.scene_show.value)
        scene = self.view.client.scene
        for name in STATIC_NODES:
            handle = scene.get_handle_by_name(name)
            if handle is not None:
                handle.visible = not showing
        handle = scene.get_handle_by_name(ROOT)
        if handle is not None:
            handle.visible = showing

    def _loop(self) -> None:
        last = time.perf_counter()
        while not self.view.closed.wait(1.0 / PLAYBACK_HZ):
            now = time.perf_counter()
            with self.view.lock:
                cursor = self.cursor
                if cursor is not None and cursor.playing:
                    if cursor.advance(now - last):
                        self.draw_frame()
                    if not cursor.playing:
                        self.view.gui.scene_play.label = "Play"
            last = now
