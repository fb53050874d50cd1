"""``grasp-studio plan`` and ``grasp-studio bench``."""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from grasp_studio.commands import (
    CHECKPOINT_DIR,
    DEFAULT_CHECKPOINT,
    SAMPLE_OBJECTS,
    SHIPPED_NETWORKS,
    JsonFlag,
)
from grasp_studio.errors import GraspStudioError
from grasp_studio.planner import Method

if TYPE_CHECKING:
    import numpy as np

    from grasp_studio.pipeline import PipelineResult

# The paper's run times (Section V; a Tesla K40m GPU machine), in milliseconds.
PAPER_MS = {"voxelize_ms": 150.0, "predict_ms": 130.0, "plan_ms": 1320.0, "total_ms": 1600.0}


def _object_points(path: Path, n_points: int, seed: int) -> np.ndarray:
    from grasp_studio.objects import load_object

    points, _ = load_object(path, labels=None).sample_points(n_points, seed=seed)
    return points


def _print_result(result: PipelineResult) -> None:
    print(
        f"{result.architecture}: {len(result.points)} points, "
        f"{int(result.grid.occupancy.sum())} occupied voxels, "
        f"{int(result.graspable_voxels.sum())} graspable (threshold {result.threshold}"
        + (f"; none reached it: best guess at {result.cut:.2f})" if result.best_guess else ")")
    )
    plan = result.plan
    assert plan is not None
    grasp = plan.grasp

    def vector(values: np.ndarray) -> str:
        return "(" + ", ".join(f"{v:+.4f}" for v in values) + ")"

    if result.graspable_source == "fallback" and result.learned_error is not None:
        print(f"the learned part gave no grasp ({result.learned_error}): planned on geometry")
    print(
        f"grasp ({plan.method}, on the {result.graspable_source} part): candidate "
        f"{plan.chosen_candidate} of {plan.n_candidates}, path {plan.chosen_path}, "
        f"score {plan.best_scores[plan.chosen_candidate]:.1f}"
    )
    print(f"  position {vector(grasp.position)} m  (midway between the fingertip pads)")
    print(f"  approach {vector(grasp.approach)}    (+z of the grasp frame)")
    print(f"  closing  {vector(grasp.closing)}    (+y of the grasp frame)")
    print(f"  width    {grasp.width * 100:.1f} cm")
    reasons = ", ".join(f"{name} {count}" for name, count in plan.reason_counts().items() if count)
    print(f"paths: {reasons}")
    stages = ", ".join(f"{name[:-3]} {value:.1f}" for name, value in result.timings.items())
    planner_stages = ", ".join(
        f"{name[:-3]} {value:.1f}" for name, value in plan.timings.items() if name != "total_ms"
    )
    print(f"time (ms): {stages}")
    print(f"  planner (ms): {planner_stages}")


@dataclass(frozen=True)
class PlanConfig:
    """How ``grasp-studio plan`` plans.

    Attributes:
        checkpoint: Network checkpoint (.safetensors).
        table_z: Height of the table plane in the object's frame.
        threshold: Probability at or above which a voxel counts as graspable.
        method: Planner: the paper's procedure, the improved one, or learned (the improved
            one's checked paths ranked by predicted success).
        graspable: What the planner plans on: learned (the network's part), learned+fallback
            (geometry when the learned part gives no grasp), geometry, or auto (by method:
            paper learned, improved learned+fallback).
        no_denoise: Plan on the cloud as it is (no table crop, stray removal or surface
            projection).
        n_points: Points sampled from a mesh (a point cloud is subsampled to at most this).
        seed: Sampling and K-means seed.
        tta: Test-time augmentation: average the network over the 8 top-view symmetries
            (8 forward passes; see the README for what it changes).
        device: auto, cpu or cuda.
    """

    checkpoint: Path = DEFAULT_CHECKPOINT
    table_z: float = 0.0
    threshold: float = 0.5
    method: Method = "improved"
    graspable: Literal["auto", "learned", "learned+fallback", "geometry"] = "auto"
    no_denoise: bool = False
    n_points: int = 20_000
    seed: int = 0
    tta: bool = False
    device: str = "cpu"


def plan(
    file: tyro.conf.Positional[Path],
    /,
    # A default instance: tyro reads the defaults from it; nothing mutates it.
    config: Annotated[PlanConfig, tyro.conf.arg(name="")] = PlanConfig(),
    *,
    json_output: JsonFlag = False,
    out: Path | None = None,
) -> None:
    """Plan a grasp for a mesh or point-cloud file: print the grasp and the time of each stage.

    The object is loaded in its resting frame (z up, metres, lowest point at z = 0), so the
    table is at z = 0 unless told otherwise.

    Args:
        file: Mesh (OBJ, OFF, PLY, STL, GLB) or point cloud (PLY, PCD, XYZ, TXT, NPY).
        config: How to plan.
        json_output: Print one JSON object instead of text.
        out: Also write the whole plan (every intermediate) to this .npz file.
    """
    from grasp_studio.pipeline import PipelineConfig, run_pipeline
    from grasp_studio.planner import PlannerConfig
    from grasp_studio.predict import Predictor

    c = config
    if c.n_points < 1:
        raise GraspStudioError(f"--n-points must be at least 1, got {c.n_points}")
    points = _object_points(file, c.n_points, c.seed)
    predictor = Predictor.from_checkpoint(
        c.checkpoint, device=c.device, test_time_augmentation=c.tta
    )
    graspable = None if c.graspable == "auto" else c.graspable
    chain = PipelineConfig(
        threshold=c.threshold, planner=PlannerConfig(method=c.method, graspable=graspable)
    )
    if c.no_denoise:
        chain = dataclasses.replace(chain, denoise=None)
    result = run_pipeline(points, predictor, table_z=c.table_z, config=chain, seed=c.seed)
    if result.error is not None:
        raise result.error
    assert result.plan is not None
    if out is not None:
        result.plan.to_npz(out)
    if json_output:
        print(json.dumps({"file": str(file), **result.summary()}))
    else:
        _print_result(result)
        if out is not None:
            print(f"plan written to {out}")


def _sample_object_points(objects: Path, n_points: int) -> dict[str, np.ndarray]:
    """Points of the sample objects (one per category), else of generated ones."""
    from grasp_studio.objects import KNOWN_CATEGORIES, generate_object, list_object_files

    found: dict[str, np.ndarray] = {}
    seen: set[str] = set()
    if objects.is_dir():
        for path in list_object_files(objects):
            category = path.stem.split("-")[0]
            if path.name.endswith(".labels.npz") or category not in KNOWN_CATEGORIES:
                continue
            if category not in seen:
                seen.add(category)
                found[path.stem] = _object_points(path, n_points, 0)
    if not found:
        for category in KNOWN_CATEGORIES:
            found[f"{category} (generated)"], _ = generate_object(category, 0).sample_points(
                n_points, seed=0
            )
    return found


@dataclass(frozen=True)
class BenchConfig:
    """What ``grasp-studio bench`` times.

    Attributes:
        checkpoints: Folder holding resunet/unet/encdec .safetensors.
        objects: Folder of sample objects (generated objects stand in if it has none).
        repeats: Timed runs per object and network.
        warmup: Untimed runs per object and network first.
        n_points: Points per object.
        method: Planner method timed.
        threshold: Graspable probability threshold.
        tta: Test-time augmentation: average the network over the 8 top-view symmetries
            (8 forward passes; see the README for what it changes).
        device: auto, cpu or cuda.
        precision: fp32 (the figure quoted: most CPUs have no native bf16), or auto / bf16
            for bf16 autocast of the dense networks where the CPU has it.
        threads: Torch CPU threads (0: leave torch's default).
    """

    checkpoints: Path = CHECKPOINT_DIR
    objects: Path = SAMPLE_OBJECTS
    repeats: int = 20
    warmup: int = 3
    n_points: int = 20_000
    method: Method = "improved"
    threshold: float = 0.5
    tta: bool = False
    device: str = "cpu"
    precision: Literal["auto", "fp32", "bf16"] = "fp32"
    threads: int = 0

    def validate(self) -> None:
        """Raise :class:`GraspStudioError` for settings that cannot work."""
        if self.repeats < 1 or self.warmup < 0 or self.threads < 0:
            raise GraspStudioError("need --repeats >= 1, --warmup >= 0 and --threads >= 0")


def bench(
    # A default instance: tyro reads the defaults from it; nothing mutates it.
    config: Annotated[BenchConfig, tyro.conf.arg(name="")] = BenchConfig(),
    *,
    json_output: JsonFlag = False,
) -> None:
    """Time the chain (cleaning, voxelize, predict, plan, total) per network; medians after
    a warm-up.

    Runs every sample object (one per known category) ``repeats`` times for each network whose
    checkpoint exists, and prints the medians beside the paper's figures (measured on other
    hardware: a Tesla K40m GPU machine). Wall-clock and CPU-time medians both: on a busy
    machine the wall clock also counts the time spent waiting for a core.

    Args:
        config: What to time.
        json_output: Print one JSON object instead of a table.
    """
    import os

    import torch

    from grasp_studio.hardware import cpu_description, describe_cpu
    from grasp_studio.pipeline import PipelineConfig, run_pipeline
    from grasp_studio.planner import PlannerConfig
    from grasp_studio.predict import Predictor

    config.validate()
    if config.threads:
        torch.set_num_threads(config.threads)
    checkpoints = config.checkpoints
    available = [
        name for name in SHIPPED_NETWORKS if (checkpoints / f"{name}.safetensors").is_file()
    ]
    if not available:
        raise GraspStudioError(f"{checkpoints}: no resunet/unet/encdec .safetensors checkpoint")
    samples = _sample_object_points(config.objects, config.n_points)
    chain = PipelineConfig(threshold=config.threshold, planner=PlannerConfig(method=config.method))
    stages = ("denoise_ms", *PAPER_MS)
    wall: dict[str, dict[str, float]] = {}
    cpu: dict[str, dict[str, float]] = {}
    failures: dict[str, int] = {}
    precisions: dict[str, str] = {}
    for name in available:
        predictor = Predictor.from_checkpoint(
            checkpoints / f"{name}.safetensors",
            device=config.device,
            precision=config.precision,
            test_time_augmentation=config.tta,
        )
        precisions[name] = "bf16" if predictor.bf16 else "fp32"
        runs: dict[str, list[float]] = {key: [] for key in stages}
        cpu_runs: dict[str, list[float]] = {key: [] for key in stages}
        failures[name] = 0
        for points in samples.values():
            for index in range(config.warmup + config.repeats):
                result = run_pipeline(points, predictor, table_z=0.0, config=chain)
                if index < config.warmup:
                    continue
                failures[name] += result.error is not None
                for key in runs:
                    runs[key].append(result.timings[key])
                    cpu_runs[key].append(result.cpu_timings[key])
        wall[name] = {key: statistics.median(values) for key, values in runs.items()}
        cpu[name] = {key: statistics.median(values) for key, values in cpu_runs.items()}
    network = "resunet" if "resunet" in wall else available[0]
    cpu_info = cpu_description()
    report = {
        **wall[network],
        "cpu_ms": cpu[network],
        "network": network,
        "per_network": wall,
        "per_network_cpu_ms": cpu,
        "failed_plans": failures,
        "objects": list(samples),
        "n_points": config.n_points,
        "repeats": config.repeats,
        "method": config.method,
        "tta": config.tta,
        "torch_threads": torch.get_num_threads(),
        "cpu": cpu_info,
        "precision": precisions[network],
        "per_network_precision": precisions,
        "load_average": os.getloadavg()[0],
        "paper_ms": PAPER_MS,
        "paper_hardware": "Tesla K40m GPU machine (other hardware)",
    }
    if json_output:
        print(json.dumps(report))
        return
    print(f"{describe_cpu(cpu_info)}, {precisions[network]}")
    print(
        f"{len(samples)} objects × {config.repeats} runs, {config.n_points} points, planner "
        f"{config.method}{', test-time augmentation' if config.tta else ''}, "
        f"{torch.get_num_threads()} torch threads, load average {os.getloadavg()[0]:.1f}; "
        "medians in ms, wall clock (CPU time)"
    )
    print(f"{'stage':<10}" + "".join(f"{name:>18}" for name in available) + f"{'paper*':>10}")
    for key in stages:
        row = "".join(
            f"{f'{wall[name][key]:.1f} ({cpu[name][key]:.1f})':>18}" for name in available
        )
        paper = f"{PAPER_MS[key]:>10.0f}" if key in PAPER_MS else f"{'—':>10}"
        print(f"{key[:-3]:<10}{row}{paper}")
    print(
        "* the paper's Res-U-Net figures (0.15 / 0.13 / 1.32 / 1.60 s) on other hardware "
        "(a Tesla K40m GPU machine); its voxelize time includes perception."
    )
    if any(failures.values()):
        print(f"plans that failed (no graspable or no feasible path): {failures}", file=sys.stderr)
