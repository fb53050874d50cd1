"""grasp_studio: the paper "Learning to Grasp 3D Objects using Deep Residual U-Nets", usable.

The chain, one module per stage: ``objects`` → ``denoise`` → ``voxelize`` → ``predict`` →
``planner`` (``pipeline`` runs them in one call); ``simulation`` runs a grasp in PyBullet and
``studio`` is the browser studio (viser). See the README and ``docs/``.

The names below are imported on first use, so that ``import grasp_studio`` (and the command
line's ``--help``) does not pull in torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from grasp_studio.lazy import lazy_exports

if TYPE_CHECKING:
    from grasp_studio.checkpoints import CheckpointError, CheckpointInfo, load_checkpoint
    from grasp_studio.dataset import DatasetError, GraspDataset, load_dataset, split_by_model
    from grasp_studio.errors import GraspStudioError
    from grasp_studio.evaluation import EvaluationResult, evaluate
    from grasp_studio.grasp import FRANKA_LIKE, Grasp, GripperSpec
    from grasp_studio.networks import (
        EncoderDecoder,
        ResUNet,
        ResUNetPreActivation,
        UNet,
        build_network,
    )
    from grasp_studio.objects import GraspObject, generate_object, load_object
    from grasp_studio.pipeline import PipelineResult, run_pipeline, select_graspable_voxels
    from grasp_studio.planner import GraspPlan, PlannerConfig, PlanningError, plan_grasp
    from grasp_studio.predict import Predictor
    from grasp_studio.voxelize import GridTransform, VoxelGrid, VoxelizeError, voxelize_points

__version__ = "0.1.0"

# Each public name and the module that defines it.
_HOMES: dict[str, str] = {
    "CheckpointError": "grasp_studio.checkpoints",
    "CheckpointInfo": "grasp_studio.checkpoints",
    "load_checkpoint": "grasp_studio.checkpoints",
    "DatasetError": "grasp_studio.dataset",
    "GraspDataset": "grasp_studio.dataset",
    "load_dataset": "grasp_studio.dataset",
    "split_by_model": "grasp_studio.dataset",
    "GraspStudioError": "grasp_studio.errors",
    "EvaluationResult": "grasp_studio.evaluation",
    "evaluate": "grasp_studio.evaluation",
    "FRANKA_LIKE": "grasp_studio.grasp",
    "Grasp": "grasp_studio.grasp",
    "GripperSpec": "grasp_studio.grasp",
    "EncoderDecoder": "grasp_studio.networks",
    "ResUNet": "grasp_studio.networks",
    "ResUNetPreActivation": "grasp_studio.networks",
    "UNet": "grasp_studio.networks",
    "build_network": "grasp_studio.networks",
    "GraspObject": "grasp_studio.objects",
    "generate_object": "grasp_studio.objects",
    "load_object": "grasp_studio.objects",
    "PipelineResult": "grasp_studio.pipeline",
    "run_pipeline": "grasp_studio.pipeline",
    "select_graspable_voxels": "grasp_studio.pipeline",
    "GraspPlan": "grasp_studio.planner",
    "PlannerConfig": "grasp_studio.planner",
    "PlanningError": "grasp_studio.planner",
    "plan_grasp": "grasp_studio.planner",
    "Predictor": "grasp_studio.predict",
    "GridTransform": "grasp_studio.voxelize",
    "VoxelGrid": "grasp_studio.voxelize",
    "VoxelizeError": "grasp_studio.voxelize",
    "voxelize_points": "grasp_studio.voxelize",
}

__all__ = [
    "FRANKA_LIKE",
    "CheckpointError",
    "CheckpointInfo",
    "DatasetError",
    "EncoderDecoder",
    "EvaluationResult",
    "Grasp",
    "GraspDataset",
    "GraspObject",
    "GraspPlan",
    "GraspStudioError",
    "GridTransform",
    "GripperSpec",
    "PipelineResult",
    "PlannerConfig",
    "PlanningError",
    "Predictor",
    "ResUNet",
    "ResUNetPreActivation",
    "UNet",
    "VoxelGrid",
    "VoxelizeError",
    "build_network",
    "evaluate",
    "generate_object",
    "load_checkpoint",
    "load_dataset",
    "load_object",
    "plan_grasp",
    "run_pipeline",
    "select_graspable_voxels",
    "split_by_model",
    "voxelize_points",
]


__getattr__ = lazy_exports(__name__, _HOMES, globals())


def __dir__() -> list[str]:
    return sorted([*globals(), *_HOMES])
