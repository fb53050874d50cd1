"""K-fold cross-validation of a training recipe, and the statistics that rank recipes by it.

A candidate is a folder of runs, one per fold (``fold0`` … ``fold{K-1}``), each a plain
``grasp-studio train --folds K --fold k`` run. Candidates are compared fold by fold (paired),
since every candidate is tested on the same folds. See docs/training.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def finished_epochs(stem: Path) -> int:
    """Epochs in the training log of the run with ``--out stem`` (0 when it has none)."""
    import csv

    log = stem.with_name(stem.name + ".log.csv")
    if not log.exists():
        return 0
    with log.open() as handle:
        return sum(1 for _ in csv.DictReader(handle))


def fold_stem(runs: Path, fold: int) -> Path:
    """The ``--out`` stem of a candidate's run on ``fold``."""
    return runs / f"fold{fold}"


@dataclass(frozen=True)
class Interval:
    """A mean with its two-sided 95 % t-interval over ``n`` values (NaN bounds for n < 2)."""

    mean: float
    low: float
    high: float
    n: int

    def to_dict(self) -> dict[str, float | int]:
        """JSON-friendly form."""
        return {"mean": self.mean, "low": self.low, "high": self.high, "n": self.n}


def t_interval(values: np.ndarray | list[float]) -> Interval:
    """Mean and 95 % t-interval of ``values``."""
    from scipy import stats

    data = np.asarray(values, dtype=np.float64)
    if len(data) == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    if len(data) < 2:
        return Interval(float(data.mean()), math.nan, math.nan, 1)
    half = stats.t.ppf(0.975, len(data) - 1) * data.std(ddof=1) / math.sqrt(len(data))
    return Interval(
        float(data.mean()), float(data.mean() - half), float(data.mean() + half), len(data)
    )


def paired_difference(first: Mapping[int, float], second: Mapping[int, float]) -> Interval:
    """Mean of ``first − second`` over the keys (folds, splits) both have, paired t-interval."""
    common = sorted(set(first) & set(second))
    return t_interval([first[key] - second[key] for key in common])
