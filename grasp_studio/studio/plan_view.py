"""The prediction and plan of a tab's latest result: scene overlay and the Predict panel.

:class:`PlanView` draws the predicted voxels (coloured by probability), the clusters, each
candidate's fan of approach paths, the PCA axes and the gripper of the picked candidate, and
writes the panel's summary, score histogram and timings.

The fans are drawn to be read, not to scale: each path is :func:`~grasp_studio.studio.drawing.
fan_length` long (about half the object) instead of the planner's approach distance, the best
few paths of each fan stand out in their score colour, the chosen one in red, and the rest are
faint. Each fan sits under its own node (``/plan/fans/<c>``) with a checkbox of its own. The
grasps the clearance check dropped (``GraspPlan.dropped``) are drawn under ``/plan/dropped``,
hidden until *Show dropped grasps* is ticked: their paths, and the first few grippers.
Display toggles only change visibility: nothing is sent again.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.planner import GRIPPER_HITS_TABLE, REASONS, START_BELOW_TABLE
from grasp_studio.studio.colors import (
    AXIS_COLOR,
    BEST_PATH_COLOR,
    CLUSTER_COLORS,
    PROBABILITY_COLORMAP,
    REMOVED_PATH_COLOR,
    SCORE_COLORMAP,
    histogram_image,
    map_colors,
    score_range,
)
from grasp_studio.studio.drawing import draw_gripper, draw_voxels, fan_length, fan_lines
from grasp_studio.studio.panels import guarded
from grasp_studio.studio.success_view import (
    SUCCESS_COLORMAP,
    fan_values,
    success_note,
    top_candidates_table,
)

if TYPE_CHECKING:
    from grasp_studio.studio.view import ClientView

PROBABILITY_OPACITY = 0.7
GRIPPER_OPACITY = 0.45
# Paths per fan drawn in full colour (lowest score among those that passed every check).
TOP_PATHS = 5
# Dropped grasps drawn with their gripper (the first ones tried); the rest as paths only.
DROPPED_GRIPPERS = 6
DROPPED_COLOR = (255, 140, 0)


class PlanView:
    """Draws a result into one tab.

    Args:
        view: The tab.
    """

    def __init__(self, view: ClientView) -> None:
        self.view = view
        self.gripper: dict[str, Any] = {}
        self.fan_toggles: list[Any] = []
        self.hidden_fans: set[int] = set()
        # The arrays the drawn /pred/voxels show: an unchanged prediction is not sent again.
        self._drawn_prediction: tuple[np.ndarray, np.ndarray] | None = None

    # --- a new result --------------------------------------------------------------------

    def forget(self) -> None:
        """The scene was cleared (another object): draw everything anew next time."""
        self.gripper = {}
        self._drawn_prediction = None

    def draw(self) -> None:
        """Draw the session's result: overlay, clusters, fans, axes, gripper and the panel."""
        result = self.view.session.result
        if result is None:
            return
        g, scene = self.view.gui, self.view.client.scene
        self._draw_prediction(result)
        timings = result.timings
        cached = " (cached)" if result.prediction_cached else ""
        g.timings.content = (
            f"**Timing** · voxelize {timings['voxelize_ms']:.0f} ms · "
            f"predict {timings['predict_ms']:.0f} ms{cached} · plan {timings['plan_ms']:.0f} ms"
        )
        plan = result.plan
        scene.remove_by_name("/plan")
        scene.remove_by_name("/grasp")
        self.gripper = {}
        if plan is None:
            g.top_candidates.content = ""
            self._sync_fan_toggles(0, -1)
            g.plan_info.content = f"**No grasp:** {result.error}{best_guess_note(result)}"
            g.histogram.image = histogram_image(np.zeros(0), value_range=(0, 1))
        else:
            self._draw_plan(plan)
        self.apply_visibility()
        self.view.playback.draw_visibility()

    def _draw_prediction(self, result: Any) -> None:
        mask = np.asarray(result.graspable_voxels, dtype=bool)
        probabilities = np.asarray(result.probabilities)[mask]
        drawn = self._drawn_prediction
        scene = self.view.client.scene
        if (
            drawn is not None
            and np.array_equal(drawn[0], mask)
            and np.array_equal(drawn[1], probabilities)
            and (mask.any() == (scene.get_handle_by_name("/pred/voxels") is not None))
        ):
            return
        scene.remove_by_name("/pred/voxels")
        self._drawn_prediction = (mask, probabilities)
        if not mask.any():
            return
        transform = result.grid.transform
        draw_voxels(
            scene,
            "/pred/voxels",
            transform.index_to_world(np.argwhere(mask)),
            transform.voxel_size,
            map_colors(probabilities, PROBABILITY_COLORMAP, 0.0, 1.0),
            opacity=PROBABILITY_OPACITY,
        )

    def _draw_plan(self, plan: Any) -> None:
        g, scene = self.view.gui, self.view.client.scene
        m = plan.n_candidates
        options = ["chosen", *[f"candidate {c}" for c in range(m)]]
        if tuple(g.candidate.options) != tuple(options):
            g.candidate.options = options
        self._sync_fan_toggles(m, int(plan.chosen_candidate))
        # The fan shows the table filter; the object checks only decide the best path.
        table_ok = ~np.isin(plan.reasons, (START_BELOW_TABLE, GRIPPER_HITS_TABLE))
        scores_range = score_range(plan.scores[table_ok])
        scene.add_point_cloud(
            "/plan/clusters",
            plan.graspable_points,
            CLUSTER_COLORS[plan.cluster_labels % len(CLUSTER_COLORS)],
            point_size=float(g.point_size.value) / 1000.0 * 1.6,
            point_shape="circle",
            precision="float32",
        )
        for c, centroid in enumerate(plan.centroids):
            red, green, blue = (int(v) for v in CLUSTER_COLORS[c % len(CLUSTER_COLORS)])
            scene.add_icosphere(
                f"/plan/centroids/{c}",
                radius=0.004,
                position=tuple(centroid),
                color=(red, green, blue),
            )
        length = fan_length(plan.object_points, plan.gripper.approach_distance)
        for c in range(m):
            self._draw_fan(plan, c, table_ok[c], length=length, scores_range=scores_range)
        self._draw_dropped(plan, length)
        # The part's PCA axis, and the axis each candidate was scored against (its cluster's
        # own where that was elongated enough).
        half = 1.2 * length
        centres = np.vstack([plan.part_centre, plan.centroids])
        axes = np.vstack([plan.part_axis, plan.candidate_axes])
        lengths = np.r_[half, np.full(m, 0.4 * half)][:, None]
        scene.add_line_segments(
            "/plan/axis",
            np.stack([centres - lengths * axes, centres + lengths * axes], axis=1),
            AXIS_COLOR,
            thickness=2.5,
            thickness_units="screen",
        )
        self.draw_picked()

    def _draw_fan(
        self,
        plan: Any,
        c: int,
        table_ok: np.ndarray,
        *,
        length: float,
        scores_range: tuple[float, float],
    ) -> None:
        scene, name = self.view.client.scene, f"/plan/fans/{c}"
        values, feasible, by_success = fan_values(plan, c, str(self.view.gui.fan_colour.value))
        lines = fan_lines(
            plan.centroids[c],
            plan.approach_directions,
            values,
            table_ok,
            feasible,
            length=length,
            top=TOP_PATHS,
            score_range=(0.0, 1.0) if by_success else scores_range,
            colormap=SUCCESS_COLORMAP if by_success else SCORE_COLORMAP,
        )
        layers = (
            ("faint", lines.faint, lines.faint_colors, 1.0),
            ("removed", lines.removed, REMOVED_PATH_COLOR, 0.8),
            ("top", lines.top, lines.top_colors, 3.0),
        )
        for layer, segments, colors, thickness in layers:
            if len(segments):
                scene.add_line_segments(
                    f"{name}/{layer}",
                    segments,
                    colors,
                    thickness=thickness,
                    thickness_units="screen",
                )
        best = int(plan.best_paths[c])
        if best >= 0:
            centroid = plan.centroids[c]
            start = centroid - 1.15 * length * plan.approach_directions[best]
            scene.add_line_segments(
                f"{name}/best",
                np.stack([start, centroid])[None],
                BEST_PATH_COLOR,
                thickness=4.5,
                thickness_units="screen",
            )

    def _draw_dropped(self, plan: Any, length: float) -> None:
        """The grasps the clearance check dropped: their paths and the first grippers."""
        dropped = np.asarray(getattr(plan, "dropped", np.zeros((0, 2))), dtype=np.int64)
        if not len(dropped):
            return
        scene = self.view.client.scene
        candidates, paths = dropped[:, 0], dropped[:, 1]
        ends = plan.centroids[candidates]
        starts = ends - 1.15 * length * plan.approach_directions[paths]
        scene.add_line_segments(
            "/plan/dropped/paths",
            np.stack([starts, ends], axis=1),
            DROPPED_COLOR,
            thickness=2.0,
            thickness_units="screen",
        )
        for k, (c, p) in enumerate(dropped[:DROPPED_GRIPPERS]):
            grasp = plan.path_grasp(int(c), int(p))
            draw_gripper(
                scene,
                f"/plan/dropped/gripper_{k}",
                grasp.width,
                pose=grasp.pose(),
                spec=plan.gripper,
                color=DROPPED_COLOR,
                opacity=0.2,
            )

    # --- per-fan checkboxes ----------------------------------------------------------------

    def _sync_fan_toggles(self, m: int, chosen: int) -> None:
        """One checkbox per cluster's fan, kept across plans with the same cluster count."""
        if len(self.fan_toggles) != m:
            for toggle in self.fan_toggles:
                toggle.remove()
            self.fan_toggles = []
            self.hidden_fans = {c for c in self.hidden_fans if c < m}
            with self.view.gui.fans:
                for c in range(m):
                    toggle = self.view.client.gui.add_checkbox(
                        f"Fan {c}", c not in self.hidden_fans
                    )
                    toggle.on_update(
                        guarded(self.view, functools.partial(self._fan_toggled, c, toggle), "Fan")
                    )
                    self.fan_toggles.append(toggle)
        for c, toggle in enumerate(self.fan_toggles):
            label = f"Fan {c} (chosen)" if c == chosen else f"Fan {c}"
            if toggle.label != label:
                toggle.label = label

    def _fan_toggled(self, c: int, toggle: Any) -> None:
        self._set_fan(c, bool(toggle.value))

    def _set_fan(self, c: int, shown: bool) -> None:
        if shown:
            self.hidden_fans.discard(c)
        else:
            self.hidden_fans.add(c)
        self.apply_visibility()

    def show_fan(self, c: int, shown: bool) -> None:
        """Show or hide the fan of cluster ``c`` (as its checkbox does)."""
        self.fan_toggles[c].value = shown

    # --- display toggles -------------------------------------------------------------------

    def apply_visibility(self) -> None:
        """Apply the Predict panel's checkboxes to the drawn nodes (nothing is re-sent)."""
        g, scene = self.view.gui, self.view.client.scene

        def show(name: str, visible: bool) -> None:
            handle = scene.get_handle_by_name(name)
            if handle is not None and handle.visible != visible:
                handle.visible = visible

        show("/pred/voxels", bool(g.show_prediction.value))
        show("/plan/clusters", bool(g.show_clusters.value))
        show("/plan/centroids", bool(g.show_clusters.value))
        show("/plan/fans", bool(g.show_fan.value))
        show("/plan/dropped", bool(g.show_dropped.value))
        for c in range(len(self.fan_toggles)):
            show(f"/plan/fans/{c}", c not in self.hidden_fans)
            show(f"/plan/fans/{c}/removed", bool(g.show_removed.value))

    def draw_picked(self) -> None:
        """The picked candidate: its gripper, score histogram and the plan summary."""
        result = self.view.session.result
        if result is None or result.plan is None:
            return
        plan = result.plan
        g, scene = self.view.gui, self.view.client.scene
        scene.remove_by_name("/grasp")
        self.gripper = {}
        grasp = self.picked_grasp()
        if grasp is not None:
            self.gripper = draw_gripper(
                scene,
                "/grasp/gripper",
                grasp.width,
                pose=grasp.pose(),
                spec=plan.gripper,
                opacity=GRIPPER_OPACITY,
            )
        picked = self.picked_candidate()
        table_ok = ~np.isin(plan.reasons, (START_BELOW_TABLE, GRIPPER_HITS_TABLE))
        scores_range = score_range(plan.scores[table_ok])
        g.histogram.image = histogram_image(
            plan.scores[picked][table_ok[picked]], value_range=scores_range, colormap=SCORE_COLORMAP
        )
        g.score_range.content = f"{scores_range[0]:.1f} ← score → {scores_range[1]:.1f}"
        removed = int((~table_ok).sum())
        g.plan_info.content = (
            f"**m = {plan.n_candidates} cluster(s)** · "
            f"{len(plan.graspable_points):,} graspable points  \n"
            f"candidate {picked}: best path {plan.best_paths[picked]} "
            f"(score {plan.best_scores[picked]:.2f}) · "
            f"table removed {removed:,} of {plan.scores.size:,} paths"
            f"{success_note(plan, picked)}{dropped_note(plan)}{best_guess_note(result)}"
        )
        g.top_candidates.content = top_candidates_table(plan)

    def picked_candidate(self) -> int:
        """The candidate chosen in the dropdown (the planner's choice by default)."""
        plan = self.view.session.result.plan
        value = self.view.gui.candidate.value
        if value.startswith("candidate "):
            candidate = int(value.split()[1])
            if candidate < plan.n_candidates and plan.best_paths[candidate] >= 0:
                return candidate
        return int(plan.chosen_candidate)

    def picked_grasp(self) -> Any:
        """The grasp of the picked candidate's best path (the planner's grasp by default)."""
        result = self.view.session.result
        if result is None or result.plan is None:
            return None
        plan = result.plan
        candidate = self.picked_candidate()
        if candidate == plan.chosen_candidate:
            return plan.grasp
        return plan.path_grasp(candidate, int(plan.best_paths[candidate]))


def dropped_note(plan: Any) -> str:
    """The panel's count of the grasps the clearance check dropped, by reason."""
    dropped = np.asarray(getattr(plan, "dropped", np.zeros((0, 2))), dtype=np.int64)
    if not len(dropped):
        return ""
    codes = plan.reasons[dropped[:, 0], dropped[:, 1]]
    counts = ", ".join(
        f"{REASONS[code]} {int((codes == code).sum())}" for code in sorted(set(codes.tolist()))
    )
    return f"  \n**Dropped {len(dropped)} grasp(s)** before this one: {counts}"


def best_guess_note(result: Any) -> str:
    """The panel's note when nothing reached the threshold and a lower cut was planned on."""
    if not result.best_guess:
        return ""
    return (
        f"  \n**Best guess:** no voxel reached {result.threshold:.2f}; planned on "
        f"probability ≥ {result.cut:.2f}"
    )
