"""grasp_studio: the paper "Learning to Grasp 3D Objects using Deep Residual U-Nets", usable.

The chain, one module per stage (arrays in, records out)::

    objects      mesh / point cloud files, generated and dataset objects  → GraspObject
    voxelize     points → 32³ occupancy grid + its world ↔ voxel transform  → VoxelGrid
    predict      occupancy → graspable probabilities (Res-U-Net, U-Net, encoder-decoder)
    planner      graspable points → K-means → Fibonacci fans → table filter → score → Grasp
    pipeline     the three above in one call, timed                        → PipelineResult
    simulation   a Grasp executed by a floating gripper in PyBullet        → TrialResult
    studio       the browser studio (viser); the only module that imports viser

Training and evaluation live in :mod:`dataset`, :mod:`networks`, :mod:`training`,
:mod:`checkpoints` and :mod:`evaluation`. ``grasp_studio.simulation`` and
``grasp_studio.studio`` are imported on their own (they pull in PyBullet and viser).
"""

from grasp_studio.checkpoints import CheckpointError, CheckpointInfo, load_checkpoint
from grasp_studio.dataset import DatasetError, GraspDataset, load_dataset, split_by_model
from grasp_studio.errors import GraspStudioError
from grasp_studio.evaluation import EvaluationResult, evaluate
from grasp_studio.grasp import FRANKA_LIKE, Grasp, GripperSpec
from grasp_studio.networks import EncoderDecoder, ResUNet, ResUNetPreActivation, UNet, build_network
from grasp_studio.objects import GraspObject, generate_object, load_object
from grasp_studio.pipeline import PipelineResult, run_pipeline, select_graspable_voxels
from grasp_studio.planner import GraspPlan, PlannerConfig, PlanningError, plan_grasp
from grasp_studio.predict import Predictor
from grasp_studio.voxelize import GridTransform, VoxelGrid, VoxelizeError, voxelize_points

__version__ = "0.1.0"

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
