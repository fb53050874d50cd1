"""Painting labels in a tab: the brush on the object, box select, undo / redo, the agreement.

:class:`Painter` turns drag and rectangle events into :class:`~grasp_studio.studio.label_state.
LabelState` strokes through the selection maths of :mod:`grasp_studio.studio.selection`, and
recolours the points. The brush is bound to a transparent proxy mesh of the object (point clouds
are not pickable): Shift+drag paints, Ctrl+Shift+drag erases, and with *Paint mode* on a plain
drag paints.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from grasp_studio.studio import StudioError
from grasp_studio.studio.colors import label_colors
from grasp_studio.studio.selection import CameraView, StrokeSelector

if TYPE_CHECKING:
    from grasp_studio.studio.view import ClientView

BRUSH_CLASSES = ("Graspable", "Not graspable")


class Painter:
    """The brush and the label edits of one tab.

    Args:
        view: The tab (its session, GUI, scene nodes and lock).
    """

    def __init__(self, view: ClientView) -> None:
        self.view = view
        self._stroke: StrokeSelector | None = None
        self._stroke_value = True
        self._last_screen_pos: tuple[float, float] = (0.0, 0.0)

    def bind_scene_events(self) -> None:
        """Ctrl+drag on the background: box select."""

        @self.view.client.scene.on_rect_select(modifier="cmd/ctrl")
        def _(event: viser.SceneRectSelectEvent) -> None:
            with self.view.lock:
                view = CameraView.from_viser(event.client.camera)
                self.box_select(view, event.screen_min, event.screen_max)

    def bind_brush(self) -> None:
        """(Re)bind the brush drags to the object's proxy mesh (after drawing a new object)."""
        proxy = self.view.nodes.get("proxy")
        if proxy is None:
            return
        proxy.remove_drag_callback("all")
        proxy.on_drag("left", modifier="shift")(self._drag_callback(None))
        proxy.on_drag("left", modifier="cmd/ctrl+shift")(self._drag_callback(False))
        if self.view.gui.paint_mode.value:
            proxy.on_drag("left", modifier=None)(self._drag_callback(None))

    def toggle_paint_mode(self) -> None:
        """Paint mode on / off (the checkbox rebinds the brush)."""
        self.view.gui.paint_mode.value = not self.view.gui.paint_mode.value

    def toggle_brush_class(self) -> None:
        """Swap the brush between graspable and not graspable."""
        current = self.view.gui.brush_class.value
        self.view.gui.brush_class.value = BRUSH_CLASSES[1 - BRUSH_CLASSES.index(current)]

    def _drag_callback(self, value: bool | None) -> Any:
        # async: viser runs async callbacks in order on its event loop, so the phases of a
        # stroke never interleave; the work per update is a few milliseconds.
        async def callback(event: viser.SceneNodeDragEvent) -> None:
            try:
                view = (
                    CameraView.from_viser(event.client.camera) if event.phase == "start" else None
                )
                with self.view.lock:
                    self.brush_event(
                        event.phase,
                        event.start_screen_pos,
                        event.end_screen_pos,
                        view=view,
                        value=value,
                    )
            except Exception as error:  # shown to the user; the studio stays up
                self.view.report(error, "Brush")

        return callback

    def brush_event(
        self,
        phase: str,
        start_screen_pos: tuple[float, float],
        end_screen_pos: tuple[float, float],
        *,
        view: CameraView | None = None,
        value: bool | None = None,
    ) -> np.ndarray:
        """One drag event of a brush stroke (start: project once; update: paint; end: commit).

        Args:
            phase: ``"start"``, ``"update"`` or ``"end"``.
            start_screen_pos: Where the drag began (normalised screen coordinates).
            end_screen_pos: Where the pointer is now.
            view: The camera (needed at ``"start"``).
            value: Label to paint; None uses the brush class.

        Returns:
            Indices of the base points whose label changed.
        """
        session, gui = self.view.session, self.view.gui
        changed = np.zeros(0, dtype=np.int64)
        if phase == "start":
            if view is None:
                raise StudioError("a stroke needs the camera at its start")
            self._stroke = StrokeSelector.from_view(
                session.input_points, view, occlusion_aware=bool(gui.occlusion.value)
            )
            self._stroke_value = (
                gui.brush_class.value == BRUSH_CLASSES[0] if value is None else value
            )
            self._last_screen_pos = (float(start_screen_pos[0]), float(start_screen_pos[1]))
            session.labels.begin_stroke()
        if self._stroke is None:
            return changed
        if phase in ("start", "update"):
            radius = float(gui.brush_size.value)
            end = (float(end_screen_pos[0]), float(end_screen_pos[1]))
            hit = self._stroke.segment(self._last_screen_pos, end, radius)
            self._last_screen_pos = end
            changed = session.labels.paint(session.source_index[hit], self._stroke_value)
            if len(changed):
                self.recolor_points()
        if phase == "end":
            self._stroke = None
            self.label_change(session.labels.end_stroke())
        return changed

    def box_select(
        self, view: CameraView, screen_min: tuple[float, float], screen_max: tuple[float, float]
    ) -> None:
        """Give the points inside a screen rectangle the brush class (one undo step)."""
        session = self.view.session
        if session.object is None:
            return
        selector = StrokeSelector.from_view(
            session.input_points, view, occlusion_aware=bool(self.view.gui.occlusion.value)
        )
        indices = session.source_index[selector.box(screen_min, screen_max)]
        value = self.view.gui.brush_class.value == BRUSH_CLASSES[0]
        self.label_change(session.labels.apply(indices, value))

    def recolor_points(self) -> None:
        """Colour the drawn points by their current labels."""
        points = self.view.nodes.get("points")
        if points is not None:
            points.colors = label_colors(self.view.session.input_labels)

    def label_change(self, change: Any) -> None:
        """After a completed edit: recolour, update the agreement, re-plan if planning on it."""
        if change is None:
            return
        self.recolor_points()
        self.update_agreement()
        if self.view.session.plan_from_labels:
            self.view.refresh()

    def undo(self) -> None:
        """Undo the last stroke."""
        self.label_change(self.view.session.labels.undo())

    def redo(self) -> None:
        """Redo the last undone stroke."""
        self.label_change(self.view.session.labels.redo())

    def invert(self) -> None:
        """Flip every label (one undo step)."""
        self.label_change(self.view.session.labels.invert())

    def clear(self) -> None:
        """Mark every point not graspable (one undo step)."""
        labels = self.view.session.labels
        self.label_change(labels.apply(np.arange(len(labels)), False))

    def update_agreement(self) -> None:
        """The Labels panel's line: IoU of painted vs predicted voxels, counts, saved state."""
        session = self.view.session
        labels = session.labels
        painted = int(labels.labels.sum())
        iou = session.agreement()
        agreement = "–" if iou is None else f"{iou * 100:.1f} %"
        saved = "unsaved changes" if labels.dirty else "saved"
        self.view.gui.agreement.content = (
            f"**Agreement (IoU painted vs predicted voxels): {agreement}**  \n"
            f"{painted:,} of {len(labels):,} points graspable · {saved}"
        )
