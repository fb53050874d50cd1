"""Paired comparison of two planners on identical trials (same objects, same seeds).

Reads two ``trials --out`` folders, pairs their trials by (object, seed), and prints each
planner's success rate, the exact McNemar test on the discordant pairs, a paired bootstrap
95 % interval of the difference (resampling objects, so that the trials of one object stay
together), and the per-category rates.

Usage: python scripts/compare_planners.py BASE_DIR NEW_DIR [--json]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def _trials(folder: Path) -> dict[tuple[str, int], dict[str, Any]]:
    lines = (folder / "trials.jsonl").read_text(encoding="utf-8").splitlines()
    records = [json.loads(line) for line in lines if line.strip()]
    return {(r["object_name"], int(r["seed"])): r for r in records}


def mcnemar_p(only_base: int, only_new: int) -> float:
    """Two-sided exact McNemar p-value (binomial test of the discordant pairs at 1/2)."""
    n = only_base + only_new
    if n == 0:
        return 1.0
    k = min(only_base, only_new)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def paired_bootstrap(
    objects: list[str], base: np.ndarray, new: np.ndarray, *, draws: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """95 % interval of mean(new − base), resampling objects with replacement."""
    names = sorted(set(objects))
    index = {name: i for i, name in enumerate(names)}
    group = np.array([index[o] for o in objects])
    difference = new.astype(float) - base.astype(float)
    sums = np.bincount(group, weights=difference, minlength=len(names))
    counts = np.bincount(group, minlength=len(names))
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(names), size=(draws, len(names)))
    means = sums[picks].sum(axis=1) / counts[picks].sum(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def compare(base_dir: Path, new_dir: Path) -> dict[str, Any]:
    base, new = _trials(base_dir), _trials(new_dir)
    keys = sorted(set(base) & set(new))
    if not keys:
        raise SystemExit("error: the two folders share no trial (object, seed)")
    b = np.array([base[k]["success"] for k in keys], dtype=bool)
    n = np.array([new[k]["success"] for k in keys], dtype=bool)
    objects = [k[0] for k in keys]
    low, high = paired_bootstrap(objects, b, n)
    categories: dict[str, dict[str, int]] = {}
    for key, sb, sn in zip(keys, b, n, strict=True):
        row = categories.setdefault(str(base[key]["category"] or "unknown"), {"n": 0})
        row["n"] += 1
        row["base"] = row.get("base", 0) + int(sb)
        row["new"] = row.get("new", 0) + int(sn)
    failures: dict[str, dict[str, int]] = {"base": {}, "new": {}}
    for name, table in (("base", base), ("new", new)):
        for key in keys:
            mode = table[key]["failure_mode"]
            if mode:
                failures[name][mode] = failures[name].get(mode, 0) + 1
    return {
        "pairs": len(keys),
        "base_success": float(b.mean()),
        "new_success": float(n.mean()),
        "only_base": int((b & ~n).sum()),
        "only_new": int((n & ~b).sum()),
        "mcnemar_p": mcnemar_p(int((b & ~n).sum()), int((n & ~b).sum())),
        "difference": float(n.mean() - b.mean()),
        "difference_95": [low, high],
        "per_category": categories,
        "failures": failures,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = compare(args.base, args.new)
    if args.json:
        print(json.dumps(result))
        return
    print(
        f"{result['pairs']} paired trials: {result['base_success']:.3f} → "
        f"{result['new_success']:.3f} (difference {result['difference']:+.3f}, 95 % "
        f"[{result['difference_95'][0]:+.3f}, {result['difference_95'][1]:+.3f}]); "
        f"discordant {result['only_base']} base-only / {result['only_new']} new-only, "
        f"McNemar p = {result['mcnemar_p']:.3f}"
    )
    for name, row in result["per_category"].items():
        print(f"  {name:<14} {row['base']:>3} → {row['new']:>3} of {row['n']}")
    print(f"  failures base: {result['failures']['base']}")
    print(f"  failures new:  {result['failures']['new']}")


if __name__ == "__main__":
    main()
