"""The planner's working records: the object resampled on its grid, and the fans of paths."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_studio.planner.reasons import FEASIBLE


@dataclass(frozen=True)
class ObjectSamples:
    """The object resampled on its 32³ grid.

    Attributes:
        voxel_size: Edge of one voxel (m); the score's distance unit.
        voxel_points: (c, 3) mean object point per occupied voxel, for the object checks.
        score_points: (s, 3) points the score sums over; score_weights: (s,) their counts.
    """

    voxel_size: float
    voxel_points: np.ndarray
    score_points: np.ndarray
    score_weights: np.ndarray


@dataclass
class PathFans:
    """The fans of approach paths (m candidates × N paths) and what the checks found.

    The same N directions serve every candidate; the checks fill in reasons, depths and
    widths in place, candidate by candidate.

    Attributes:
        approach: (N, 3) unit directions of travel, start → candidate.
        start_points: (m, N, 3) path start points on each candidate's sphere.
        angles: (m, N) angle a ∈ [0, π/2] between path and the candidate's axis.
        reasons: (m, N) uint8 code into ``REASONS`` (first failed check).
        closing: (m, N, 3) closing direction (+y) of each path's gripper.
        rolls: (m, N) roll (rad) away from "closing ⟂ axis" (improved method; else 0).
        depth_low: (m, N) shallowest grasp depth (m) the table and settings allow.
        depth_high: (m, N) deepest such depth; empty (low > high) where none works.
        depths: (m, N) how far (m) the fingertips pass beyond the candidate; NaN if unchecked.
        widths: (m, N) opening width (m); NaN where not computed.
    """

    approach: np.ndarray
    start_points: np.ndarray
    angles: np.ndarray
    reasons: np.ndarray
    closing: np.ndarray
    rolls: np.ndarray
    depth_low: np.ndarray
    depth_high: np.ndarray
    depths: np.ndarray
    widths: np.ndarray

    @property
    def outward(self) -> np.ndarray:
        """(N, 3) unit vectors from a candidate toward the path starts."""
        return -self.approach

    @property
    def feasible(self) -> np.ndarray:
        """(m, N) paths that passed every check that ran."""
        return self.reasons == FEASIBLE

    def rows(self, candidates: slice) -> PathFans:
        """The ``candidates`` rows as views: checks on them update this record."""
        k = candidates
        return PathFans(
            approach=self.approach,
            start_points=self.start_points[k],
            angles=self.angles[k],
            reasons=self.reasons[k],
            closing=self.closing[k],
            rolls=self.rolls[k],
            depth_low=self.depth_low[k],
            depth_high=self.depth_high[k],
            depths=self.depths[k],
            widths=self.widths[k],
        )
