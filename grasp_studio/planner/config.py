"""Every knob of the planner: :class:`PlannerConfig`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from grasp_studio.errors import GraspStudioError

Method = Literal["paper", "improved", "learned"]
METHODS: tuple[str, ...] = ("paper", "improved", "learned")
AxisSource = Literal["part", "local"]
DistanceUnit = Literal["voxel", "metre"]
# What the planner plans on: the network's graspable part, the geometric fallback when that
# gives no grasp, or geometry only (see grasp_studio.planner.fallback).
GraspableSource = Literal["learned", "learned+fallback", "geometry"]
GRASPABLE_SOURCES: tuple[str, ...] = ("learned", "learned+fallback", "geometry")


@dataclass(frozen=True)
class PlannerConfig:
    """Every knob of the planner (Section IV of the paper, plus the improved checks).

    Attributes:
        method: ``"paper"`` (the paper's procedure exactly), ``"improved"``, or ``"learned"``
            (the improved method's checked paths ranked by predicted success,
            :mod:`~grasp_studio.planner.learned`).
        n_paths: Approach paths per candidate (Fibonacci sphere points; paper: 256).
        epsilon: ε of the score (paper: 0.01), in squared distance units.
        n_clusters: Number of K-means clusters; None applies the size rule.
        max_clusters: Upper bound of the size rule.
        kmeans_n_init: K-means restarts (seeded).
        axis_source: ``"part"``: PCA of the whole graspable part (the paper); ``"local"``: per
            candidate the first elongated point set of its cluster, the whole graspable part,
            the object points within ``max_opening / 2`` of the candidate, the whole object
            (a small or round blob of predicted points has no reliable direction; the object
            around it, e.g. a knife lying flat, does). None picks by method (paper: part,
            improved: local).
        snap_candidates: Move each candidate from its K-means centroid onto the part: to the
            mean of the cluster's points near the point closest to the centroid (the centroid
            of a curved part such as a C-shaped handle lies in the air beside it). None picks
            by method (paper: no, improved: yes).
        min_elongation: ``"local"`` axes: a point set counts as elongated when its largest
            PCA standard deviation is at least this multiple of the second.
        min_axis_points: ``"local"`` axes: fewest points a set needs to be used.
        distance_unit: Unit of d in the score: voxels of the object's grid (the paper's
            normalised frame) or metres.
        score_cell_voxels: The score sums over the mean object point of each occupied cubic
            cell of this many voxels, weighted by its point count (None: over every point).
        table_clearance: Margin (m) the gripper must keep above the table.
        max_roll_deg: Improved: largest roll away from "closing ⟂ axis" tried to clear the table.
        roll_step_deg: Improved: step of the roll search.
        object_clearance: Improved: margin (m) around the gripper boxes and the part's width.
        tip_clearance: Improved: margin (m) the fingertips stop short of an obstacle ahead.
        table_seat: Improved: for a candidate within half the finger depth of the table, a
            descending grasp must bring the fingertips within this (m) of the table: a part
            lying low may reach down to the table where no camera saw it.
        max_depth_fraction: Improved: deepest grasp, as the fraction of the finger depth by
            which the candidate sits inside the fingers (1 would put it against the palm).
        min_depth_fraction: Improved: shallowest acceptable grasp, same unit.
        check_block: Improved: paths per candidate in the first block of object checks
            (later blocks double).
        check_every_candidate: Improved: check every candidate up to its own best path (for
            a viewer that offers each candidate's grasp); otherwise the checks stop once no
            unchecked path can beat the best passing one (the same chosen grasp, sooner).
        clearance_check: Improved: before a grasp is chosen, check its open gripper against
            the object's voxels along the approach and at the grasp
            (:mod:`~grasp_studio.planner.clearance`); a failing path is dropped with its
            reason and the next one is tried.
        max_dropped: Improved: the most paths the clearance check drops before the plan
            gives up (no feasible path).
        graspable: What to plan on: ``"learned"`` (the network's graspable part),
            ``"learned+fallback"`` (that, and when it gives no grasp the parts the gripper can
            close on by geometry, :mod:`~grasp_studio.planner.fallback`) or ``"geometry"``
            (geometry only). None picks by method (paper: learned, improved: learned+fallback).
        success_model: Learned: the success-model checkpoint (None: the shipped one).
        scored_per_candidate: Learned: the lowest-scoring checked paths of each candidate
            that the success model ranks.
    """

    method: Method = "improved"
    n_paths: int = 256
    epsilon: float = 0.01
    n_clusters: int | None = None
    max_clusters: int = 8
    kmeans_n_init: int = 1
    axis_source: AxisSource | None = None
    snap_candidates: bool | None = None
    min_elongation: float = 2.0
    min_axis_points: int = 20
    distance_unit: DistanceUnit = "voxel"
    score_cell_voxels: float | None = 2.0
    table_clearance: float = 0.002
    max_roll_deg: float = 45.0
    roll_step_deg: float = 15.0
    object_clearance: float = 0.005
    tip_clearance: float = 0.002
    table_seat: float = 0.005
    max_depth_fraction: float = 0.8
    min_depth_fraction: float = 0.0
    check_block: int = 8
    check_every_candidate: bool = False
    clearance_check: bool = True
    max_dropped: int = 32
    graspable: GraspableSource | None = None
    success_model: str | None = None
    scored_per_candidate: int = 16

    def resolved_axis_source(self) -> AxisSource:
        """The axis source in effect (``axis_source`` or the method's default)."""
        if self.axis_source is not None:
            return self.axis_source
        return "part" if self.method == "paper" else "local"

    def resolved_graspable(self) -> GraspableSource:
        """What the planner plans on (``graspable`` or the method's default)."""
        if self.graspable is not None:
            return self.graspable
        return "learned" if self.method == "paper" else "learned+fallback"

    def resolved_snap_candidates(self) -> bool:
        """Whether candidates are snapped onto the part (``snap_candidates`` or by method)."""
        if self.snap_candidates is not None:
            return self.snap_candidates
        return self.method != "paper"

    def validate(self) -> None:
        """Raise :class:`GraspStudioError` for settings that cannot work."""
        if self.method not in METHODS:
            raise GraspStudioError(f"unknown planner method {self.method!r}")
        if self.graspable is not None and self.graspable not in GRASPABLE_SOURCES:
            raise GraspStudioError(
                f"unknown graspable source {self.graspable!r}: use {', '.join(GRASPABLE_SOURCES)}"
            )
        if self.n_paths < 1:
            raise GraspStudioError(f"n_paths must be at least 1, got {self.n_paths}")
        if not self.epsilon > 0:
            raise GraspStudioError(f"epsilon must be positive, got {self.epsilon}")
        if self.n_clusters is not None and self.n_clusters < 1:
            raise GraspStudioError(f"n_clusters must be at least 1, got {self.n_clusters}")
        if self.score_cell_voxels is not None and not self.score_cell_voxels > 0:
            raise GraspStudioError("score_cell_voxels must be positive (or None: every point)")
        if (
            min(self.max_clusters, self.check_block, self.max_dropped, self.scored_per_candidate)
            < 1
        ):
            raise GraspStudioError(
                "max_clusters, check_block, max_dropped and scored_per_candidate must be at least 1"
            )
        if not 0.0 <= self.min_depth_fraction <= self.max_depth_fraction <= 1.0:
            raise GraspStudioError("need 0 <= min_depth_fraction <= max_depth_fraction <= 1")
