"""The browser studio (viser): open objects, paint labels, live predictions, plans and replays.

* :mod:`~grasp_studio.studio.state`: the session state in plain classes (no viser);
* :mod:`~grasp_studio.studio.labels`: painted labels with per-stroke undo / redo, saving;
* :mod:`~grasp_studio.studio.selection`: brush / box selection maths with an occlusion test;
* :mod:`~grasp_studio.studio.scene`: drawing helpers (fans, colour bars, gripper);
* :mod:`~grasp_studio.studio.app`: the viser wiring (:class:`~grasp_studio.studio.app.Studio`).
"""
