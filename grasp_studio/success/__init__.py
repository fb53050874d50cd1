"""The grasp-success model: P(a grasp holds) from the perceived cloud around it.

Modules: :mod:`~grasp_studio.success.features` (the local grid in the gripper's frame and
the grasp's numbers), :mod:`~grasp_studio.success.model` (the network, its checkpoint),
:mod:`~grasp_studio.success.training` (``grasps train``: the network and the analytic
baseline, held-out figures by object). The network's names load torch on first use, so
that importing the package (a command's ``--help``) stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from grasp_studio.success.features import (
    CHANNELS,
    NUMBER_NAMES,
    FeatureConfig,
    ObjectCloud,
    grasp_features,
    object_cloud,
)
from grasp_studio.success.training import SuccessTrainConfig, score_held_out, train_success_model

if TYPE_CHECKING:
    from grasp_studio.success.model import (
        SuccessError,
        SuccessInfo,
        SuccessModel,
        SuccessNet,
        cached_success_model,
        load_success_model,
        save_success_model,
    )

_MODEL_NAMES = (
    "SuccessError",
    "SuccessInfo",
    "SuccessModel",
    "SuccessNet",
    "cached_success_model",
    "load_success_model",
    "save_success_model",
)

__all__ = [
    "CHANNELS",
    "NUMBER_NAMES",
    "FeatureConfig",
    "ObjectCloud",
    "SuccessError",
    "SuccessInfo",
    "SuccessModel",
    "SuccessNet",
    "SuccessTrainConfig",
    "cached_success_model",
    "grasp_features",
    "load_success_model",
    "object_cloud",
    "save_success_model",
    "score_held_out",
    "train_success_model",
]


def __getattr__(name: str) -> Any:
    if name in _MODEL_NAMES:
        from grasp_studio.success import model

        return getattr(model, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
