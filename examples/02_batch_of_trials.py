"""A seeded batch of PyBullet trials on generated objects, summarised like the paper's Table I.

    python examples/02_batch_of_trials.py [PER_CATEGORY] [WORKERS]

``grasp-studio trials --objects generated:50 --workers 2`` runs the same batch at full size
(250 trials); the same seeds give the same outcomes with any number of workers.
"""

from __future__ import annotations

import sys
from pathlib import Path

from grasp_studio import generate_object
from grasp_studio.objects import KNOWN_CATEGORIES
from grasp_studio.simulation import BatchConfig, TrialConfig, run_trials

REPO = Path(__file__).resolve().parents[1]


def main(per_category: int, workers: int) -> None:
    """Run one trial of ``per_category`` generated objects of every known category."""
    objects = [
        generate_object(category, seed)
        for category in KNOWN_CATEGORIES
        for seed in range(per_category)
    ]
    summary = run_trials(
        objects,
        REPO / "checkpoints" / "resunet.safetensors",
        TrialConfig(perception="cameras"),
        BatchConfig(workers=workers),
        progress=lambda r: print(f"  {r.object_name}: {'ok' if r.success else r.failure_mode}"),
    )
    print(summary.table())
    print(f"{summary.n_trials} trials in {summary.wall_s:.1f} s")


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 2,
        int(sys.argv[2]) if len(sys.argv) > 2 else 1,
    )
