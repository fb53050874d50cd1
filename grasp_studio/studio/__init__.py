"""The browser studio (viser): open objects, paint labels, live predictions, plans and replays.

Plain classes, no viser (tests drive them directly):

* :mod:`~grasp_studio.studio.session`: what one tab works on (object, labels, latest result);
* :mod:`~grasp_studio.studio.label_state`: painted labels with per-stroke undo / redo;
* :mod:`~grasp_studio.studio.selection`: brush / box selection maths with an occlusion test;
* :mod:`~grasp_studio.studio.network_registry`: the networks on offer, loaded lazily and cached;
* :mod:`~grasp_studio.studio.runner`: background work where only the newest request runs;
* :mod:`~grasp_studio.studio.jobs`: the pipeline and trial jobs, wired from the stages;
* :mod:`~grasp_studio.studio.replay_cursor`: the position in a simulator replay;
* :mod:`~grasp_studio.studio.colors`: colour maps, colour bars and histograms as arrays.

The viser wiring:

* :mod:`~grasp_studio.studio.server`: :class:`~grasp_studio.studio.server.Studio`, the server
  and what all tabs share;
* :mod:`~grasp_studio.studio.catalogue`: the objects on offer and uploads;
* :mod:`~grasp_studio.studio.view`: :class:`~grasp_studio.studio.view.ClientView`, one tab;
* :mod:`~grasp_studio.studio.panels`: where the tabs' panels are assembled and bound;
* :mod:`~grasp_studio.studio.painting`: the brush, box select, undo / redo;
* :mod:`~grasp_studio.studio.label_files`: saving, loading, autosave and export of labels;
* :mod:`~grasp_studio.studio.drawing`: scene nodes (object, voxels, fans, gripper);
* :mod:`~grasp_studio.studio.plan_view`: the prediction and plan of a result, and its panel;
* :mod:`~grasp_studio.studio.playback`: trials and their replay;
* :mod:`~grasp_studio.studio.teach`: fine-tuning on the saved labels, accept-prediction;
* :mod:`~grasp_studio.studio.folder`: labelling a whole folder (next / previous, statuses,
  export of every labelled object).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from grasp_studio.errors import GraspStudioError

if TYPE_CHECKING:
    from grasp_studio.studio.server import Studio, StudioConfig

__all__ = ["Studio", "StudioConfig", "StudioError"]


class StudioError(GraspStudioError):
    """A studio action that cannot be done (no object, unknown network, bad label name)."""


def __getattr__(name: str) -> Any:
    # The server (viser, torch) is imported on first use: the plain classes of this package
    # are used without it.
    if name in ("Studio", "StudioConfig"):
        from grasp_studio.studio import server

        return getattr(server, name)
    raise AttributeError(f"module 'grasp_studio.studio' has no attribute {name!r}")
