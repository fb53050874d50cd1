"""Score success checkpoints on the same held-out outcomes.

Holds out of the collection folders the objects ``grasps train`` holds out (same fraction and
seed) and prints each checkpoint's figures there: AUC, AUC on the checked grasps, accuracy,
and per scene the top-ranked checked grasp against the improved planner's choice.

Usage: python scripts/compare_success_models.py --data DIR... --models A.safetensors B...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from grasp_studio.success import score_held_out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True)
    parser.add_argument("--models", type=Path, nargs="+", required=True)
    parser.add_argument("--held-out", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    report = score_held_out(args.data, args.models, held_out=args.held_out, seed=args.seed)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
