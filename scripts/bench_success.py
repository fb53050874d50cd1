"""Benchmark the learned planner's scoring: the success model over every shortlisted path of
one object (the local grids, the numbers and the network), median milliseconds per object.

For each sample object (its own graspable labels, 20 000 surface points) the improved
planner checks every path once; the scoring the learned planner adds is then timed
``--repeats`` times, one BLAS thread as in the planner, in wall-clock and CPU time (on a
shared machine the wall clock also counts the waits for a core). The improved planner's
whole plan is timed beside it in the same run as the reference.

Usage: python scripts/bench_success.py [--model checkpoints/success.safetensors] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from grasp_studio.commands import SAMPLE_OBJECTS
from grasp_studio.objects import list_object_files, load_object
from grasp_studio.objects.records import LABEL_SUFFIX
from grasp_studio.planner import PlannerConfig, PlanningError, plan_grasp
from grasp_studio.planner.learned import shortlist, success_model_path
from grasp_studio.success import load_success_model, object_cloud


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=success_model_path(PlannerConfig()))
    parser.add_argument("--objects", type=Path, default=SAMPLE_OBJECTS)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    model = load_success_model(args.model)
    config = PlannerConfig(method="learned", success_model=str(args.model))
    checked = dataclasses.replace(
        config, method="improved", check_block=config.n_paths, clearance_check=False
    )
    rows = []
    files = [f for f in list_object_files(args.objects) if not f.name.endswith(LABEL_SUFFIX)]
    with threadpool_limits(limits=1, user_api="blas"):
        for path in files:
            obj = load_object(path)
            points, labels = obj.sample_points(20_000, seed=0)
            if labels is None or not labels.any():
                continue
            try:
                plan = plan_grasp(points, points[labels], table_z=0.0, config=checked)
            except PlanningError:
                continue  # nothing to score on this object
            pairs = shortlist(plan, config.scored_per_candidate)
            c, p = pairs[:, 0], pairs[:, 1]
            positions = plan.centroids[c] + plan.depths[c, p, None] * plan.approach_directions[p]
            scoring, cpu, reference = [], [], []
            for _ in range(args.repeats):
                tick, cpu_tick = time.perf_counter(), time.process_time()
                cloud = object_cloud(plan.voxel_points, plan.graspable_points, 0.0)
                model.predict(
                    cloud,
                    positions,
                    plan.approach_directions[p],
                    plan.closing_directions[c, p],
                    plan.widths[c, p],
                )
                scoring.append((time.perf_counter() - tick) * 1e3)
                cpu.append((time.process_time() - cpu_tick) * 1e3)
            for _ in range(max(3, args.repeats // 4)):
                tick = time.perf_counter()
                plan_grasp(points, points[labels], table_z=0.0, config=PlannerConfig())
                reference.append((time.perf_counter() - tick) * 1e3)
            rows.append(
                {
                    "object": obj.name,
                    "scored_paths": len(pairs),
                    "scoring_ms": statistics.median(scoring),
                    "scoring_cpu_ms": statistics.median(cpu),
                    "improved_plan_ms": statistics.median(reference),
                }
            )
    result = {
        "cpu": platform.processor() or platform.machine(),
        "load_average": os.getloadavg(),
        "median_scoring_ms": statistics.median(r["scoring_ms"] for r in rows),
        "max_scoring_ms": max(r["scoring_ms"] for r in rows),
        "median_scoring_cpu_ms": statistics.median(r["scoring_cpu_ms"] for r in rows),
        "max_scoring_cpu_ms": max(r["scoring_cpu_ms"] for r in rows),
        "median_improved_plan_ms": statistics.median(r["improved_plan_ms"] for r in rows),
        "objects": rows,
    }
    if args.json:
        print(json.dumps(result))
        return
    for row in rows:
        print(
            f"{row['object']:<18} {row['scored_paths']:>4} paths scored in "
            f"{row['scoring_ms']:6.2f} ms, CPU {row['scoring_cpu_ms']:6.2f} ms "
            f"(improved plan {row['improved_plan_ms']:6.1f} ms)"
        )
    print(
        f"median {result['median_scoring_ms']:.2f} ms (CPU {result['median_scoring_cpu_ms']:.2f}"
        f"), max {result['max_scoring_ms']:.2f} ms (CPU {result['max_scoring_cpu_ms']:.2f}) "
        f"per object; load average {result['load_average'][0]:.1f}"
    )


if __name__ == "__main__":
    main()
