"""Benchmark simulated grasp trials: success per category, failure modes, median timings.

Usage::

    nice -n 10 python scripts/bench_trials.py --objects generated:50 --workers 2
    nice -n 10 python scripts/bench_trials.py --per-category 50 --workers 2 \
        --objects ../shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip
    python scripts/bench_trials.py --objects generated:10 --oracle   # ground-truth labels

``--oracle`` replaces the network by the objects' own graspable labels (complete perception),
which measures the planner and the physics alone. Writes ``OUT/summary.json`` and
``OUT/trials.jsonl`` when ``--out`` is given.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from grasp_studio.commands.batch import ObjectSource
from grasp_studio.objects import GraspObject
from grasp_studio.planner import PlannerConfig, plan_on_labels
from grasp_studio.resources import DEFAULT_CHECKPOINT
from grasp_studio.rotations import yaw_matrix
from grasp_studio.simulation import (
    BatchConfig,
    TrialConfig,
    TrialResult,
    object_placement,
    run_trial,
    run_trials,
    trial_seeds,
)


def oracle_trial(obj: GraspObject, seed: int, config: TrialConfig) -> dict[str, Any]:
    """Plan from the object's true labels at its placement, then execute the grasp."""
    points, labels = obj.sample_points(seed=seed)
    placement = object_placement(seed, config)
    rotation = yaw_matrix(placement["yaw"])
    world = points @ rotation.T + [placement["x"], placement["y"], config.table_z]
    attempt = plan_on_labels(
        world, labels, table_z=config.table_z, config=config.planner, seed=seed
    )
    if attempt.error is not None:
        return {
            "category": obj.category,
            "success": False,
            "name": obj.name,
            "seed": seed,
            "failure_mode": {"no_graspable": "no_graspable_part"}.get(
                attempt.error.reason, attempt.error.reason
            ),
            "plan_ms": attempt.plan_ms,
            "physics_ms": 0.0,
        }
    assert attempt.grasp is not None
    result = run_trial(obj, None, seed=seed, config=config, grasp=attempt.grasp)
    return {
        "category": obj.category,
        "success": result.success,
        "failure_mode": result.failure_mode,
        "plan_ms": attempt.plan_ms,
        "physics_ms": result.timings["physics_ms"],
        "name": obj.name,
        "seed": seed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="generated:50")
    parser.add_argument("--per-category", type=int, default=0)
    parser.add_argument("--trials-per-object", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    parser.add_argument("--perception", choices=["cameras", "complete"], default="cameras")
    parser.add_argument("--planner", choices=["paper", "improved"], default="improved")
    parser.add_argument("--density", type=float, default=1.0)
    parser.add_argument("--noise", type=float, default=0.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--oracle", action="store_true")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    objects = ObjectSource(args.objects, per_category=args.per_category).load(args.checkpoint)
    config = TrialConfig(
        perception=args.perception,
        density=args.density,
        noise=args.noise,
        planner=PlannerConfig(method=args.planner),
    )
    tick = time.perf_counter()
    if args.oracle:
        config = TrialConfig(perception="complete", planner=PlannerConfig(method=args.planner))
        rows = [
            oracle_trial(objects[i], s, config)
            for i, s in trial_seeds(len(objects), args.trials_per_object, args.seed)
        ]
        wall = time.perf_counter() - tick
        per_category: dict[str, list[int]] = {}
        for row in rows:
            per_category.setdefault(row["category"], []).append(int(row["success"]))
        summary = {
            "success_rate": float(np.mean([r["success"] for r in rows])),
            "per_category": {
                c: {"success": sum(v), "total": len(v)} for c, v in per_category.items()
            },
            "failure_modes": dict(Counter(r["failure_mode"] for r in rows if r["failure_mode"])),
            "n_trials": len(rows),
            "median_plan_ms": statistics.median(r["plan_ms"] for r in rows),
            "median_physics_ms": statistics.median(r["physics_ms"] for r in rows),
            "wall_s": wall,
        }
        lines = [json.dumps(r) for r in rows]
    else:
        done = []

        def report(result: TrialResult) -> None:
            done.append(result)
            print(
                f"\r{len(done)} trials, success {np.mean([r.success for r in done]):.3f}",
                end="",
                file=sys.stderr,
                flush=True,
            )

        batch = run_trials(
            objects,
            args.checkpoint,
            config,
            BatchConfig(
                trials_per_object=args.trials_per_object, seed=args.seed, workers=args.workers
            ),
            progress=report,
        )
        print(file=sys.stderr)
        summary = {
            **batch.to_dict(),
            "workers": args.workers,
            "config": {
                "perception": args.perception,
                "planner": args.planner,
                "density": args.density,
                "noise": args.noise,
                "checkpoint": str(args.checkpoint),
            },
        }
        lines = [r.to_json() for r in batch.results]
        print(batch.table(), file=sys.stderr)
    print(json.dumps(summary, indent=1))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
        (args.out / "trials.jsonl").write_text("".join(line + "\n" for line in lines))


if __name__ == "__main__":
    main()
