"""The improved method's per-path search: a roll clear of the table, depth, grip, collisions."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasp_studio.grasp import GripperSpec
from grasp_studio.planner.config import PlannerConfig
from grasp_studio.planner.geometry import cross
from grasp_studio.planner.paths import ObjectSamples, PathFans
from grasp_studio.planner.reasons import (
    FEASIBLE,
    GRIPPER_HITS_TABLE,
    HITS_OBJECT,
    NOT_CHECKED,
    NOTHING_BETWEEN_PADS,
    PART_TOO_WIDE,
    TOO_SHALLOW,
)
from grasp_studio.planner.table import lowest_gripper_offset, table_depth_limits

# A grasp counts as seated with the fingertips up to this short (m) of the part's far side.
SEAT_TOLERANCE = 0.002


def choose_rolls(
    base_closing: np.ndarray,
    approach: np.ndarray,
    centre_z: np.ndarray,
    gripper: GripperSpec,
    config: PlannerConfig,
    floor: float,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per path the smallest roll off "closing ⟂ axis" that keeps the gripper off the table.

    A roll works when some grasp depth in the configured range keeps the gripper, at its
    narrowest useful opening (twice the clearance), above the table at the grasp and the start
    pose; the object checks then repeat the test at the opening each path needs.

    Returns:
        ``(closing (m, N, 3), roll (m, N), lowest depth, highest depth)``: the depth range
        allowed by the table for the chosen roll, clipped to the configured range; empty
        (lowest > highest) where no roll works.
    """
    step = max(config.roll_step_deg, 1e-6)
    magnitudes = np.arange(step, config.max_roll_deg + 1e-9, step)
    rolls_deg = [0.0, *[sign * value for value in magnitudes for sign in (1.0, -1.0)]]
    s_min = config.min_depth_fraction * gripper.finger_depth
    s_max = config.max_depth_fraction * gripper.finger_depth
    shape = base_closing.shape[:2]
    closing = base_closing.reshape(-1, 3).copy()
    rolls = np.zeros(closing.shape[0])
    low = np.full(closing.shape[0], np.inf)
    high = np.full(closing.shape[0], -np.inf)
    base = base_closing.reshape(-1, 3)
    approach_flat = np.broadcast_to(approach, base_closing.shape).reshape(-1, 3)
    centre_flat = np.broadcast_to(centre_z, shape).reshape(-1)
    todo = np.arange(len(base))  # paths without a working roll yet: each roll tries only these
    for degrees in rolls_deg:
        if not len(todo):
            break
        angle = math.radians(degrees)
        along, turned = approach_flat[todo], base[todo]
        rolled = math.cos(angle) * turned + math.sin(angle) * cross(along, turned)
        roll_low, roll_high = table_depth_limits(
            lowest_gripper_offset(gripper, 2.0 * config.object_clearance, rolled, along),
            along[:, 2],
            centre_flat[todo],
            floor=floor,
            radius=radius,
        )
        roll_low, roll_high = np.maximum(roll_low, s_min), np.minimum(roll_high, s_max)
        works = roll_low <= roll_high
        done = todo[works]
        closing[done], rolls[done] = rolled[works], angle
        low[done], high[done] = roll_low[works], roll_high[works]
        todo = todo[~works]
    closing, rolls = closing.reshape(base_closing.shape), rolls.reshape(shape)
    low, high = low.reshape(shape), high.reshape(shape)
    return closing, rolls, low, high


@dataclass
class PathPoints:
    """The object points inside each path's palm footprint, as (point, path) pairs.

    Every check of :class:`ObjectChecks` looks only inside the palm's footprint (|x|, |y|
    within the palm box; the finger slab lies inside it), a fraction of all points × paths.
    Pairs are sorted by path, so per-path reductions are segment reductions.
    """

    path: np.ndarray  # (K,) path of each pair, ascending
    x: np.ndarray  # (K,) |x| in that path's grasp frame
    y: np.ndarray  # (K,) |y|
    z: np.ndarray  # (K,) z (along the approach, from the candidate)
    starts: np.ndarray  # (P,) first pair of each path
    nonempty: np.ndarray  # (P,) paths with at least one pair

    def reduce(self, ufunc: np.ufunc, values: np.ndarray, fill: float) -> np.ndarray:
        """Per path, ``ufunc`` over its pairs' ``values`` (``fill`` for paths without)."""
        out = np.full(len(self.starts), fill, dtype=np.float64)
        if len(values):
            out[self.nonempty] = ufunc.reduceat(values, self.starts[self.nonempty])
        return out


def grip_at(
    s: np.ndarray,
    pairs: PathPoints,
    in_slab: np.ndarray,
    bins: np.ndarray,
    n_bins: int,
    bin_size: float,
    gap_bins: int,
    gripper: GripperSpec,
    clearance: float,
    tip_clearance: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grip at fingertip depths ``s`` (P,).

    The part the fingers close on is the run of object points in the pad zone (the finger
    slab between palm and fingertips) outward from the candidate along |y|, up to the first
    gap wide enough for a finger and its clearance: the fingers go into that gap.

    Returns:
        (something between the pads, opening, deepest s the fingers allow): the fingertips
        must stop short of any object point ahead of them in their own slab.
    """
    n_paths = len(s)
    s_pair = s[pairs.path]
    pad_zone = in_slab & (pairs.z >= s_pair - gripper.finger_depth) & (pairs.z <= s_pair)
    flat = (bins + n_bins * pairs.path)[pad_zone]
    occupied = np.bincount(flat, minlength=n_paths * n_bins).reshape(n_paths, n_bins) > 0
    filled = np.concatenate([np.zeros((n_paths, 1), np.int64), np.cumsum(occupied, axis=1)], 1)
    gap_free = filled[:, gap_bins:] - filled[:, :-gap_bins] == 0  # (P, n_bins - gap_bins + 1)
    first_gap = np.where(gap_free.any(axis=1), np.argmax(gap_free, axis=1), n_bins)
    part_edge = first_gap * bin_size
    width = 2.0 * part_edge + 2.0 * clearance
    edge_pair = part_edge[pairs.path]
    ahead = (
        in_slab
        & (pairs.y >= edge_pair)
        & (pairs.y <= edge_pair + gripper.finger_thickness + 2 * clearance)
        & (pairs.z > s_pair - gripper.finger_depth)
    )
    finger_limit = pairs.reduce(np.minimum, np.where(ahead, pairs.z, np.inf), np.inf)
    return first_gap > 0, width, finger_limit - tip_clearance


class ObjectChecks:
    """Depth, width, table and object-collision checks of a plan's paths, in score order.

    In the grasp frame of a path centred on the candidate, with the fingertips ``s`` beyond the
    candidate along the approach (``s`` within the table's range and the configured depths):

    * the palm box swept back along the approach must hold no object point: this bounds ``s``
      above by the nearest point in the palm's footprint;
    * the part between the pads is the run of object points in the finger slab from the
      candidate outward along |y| up to the first gap a finger fits in (``grip_at``); the
      opening is its extent plus clearance each side and must not exceed the maximum;
    * the fingers must meet no object point on their way in: where they would, the grasp
      backs off once to stop the fingertips short of it, and of the table at that opening;
    * the grasp must be seated: the fingertips reach the far side of the part within
      ``max_opening / 4`` of the candidate (not grazing it), unless the table stops them; for
      a candidate lying low, a descending grasp reaches to ``table_seat`` of the table.

    The deepest such ``s`` is kept. Paths are checked in blocks (growing, per candidate),
    lowest score first; a path not reached keeps ``NOT_CHECKED``. The checks update the
    fans' ``reasons``, ``depths`` and ``widths`` in place.

    Args:
        samples: The object on its grid (its voxel points are what the gripper must miss).
        centres: (m, 3) the candidates.
        scores: (m, N) the paths' scores.
        fans: The paths, after the table filter (``FEASIBLE`` marks those to check).
        gripper: Gripper geometry.
        config: Planner settings.
        table_z: Height of the table plane.
    """

    def __init__(
        self,
        samples: ObjectSamples,
        centres: np.ndarray,
        scores: np.ndarray,
        fans: PathFans,
        gripper: GripperSpec,
        config: PlannerConfig,
        table_z: float,
    ) -> None:
        self.samples, self.centres, self.scores, self.fans = samples, centres, scores, fans
        self.gripper, self.config = gripper, config
        self.floor = table_z + config.table_clearance
        fd = gripper.finger_depth
        open_paths = fans.reasons == FEASIBLE
        self.low = np.maximum(fans.depth_low, config.min_depth_fraction * fd)
        self.high = np.minimum(fans.depth_high, config.max_depth_fraction * fd)
        self.order = np.argsort(np.where(open_paths, scores, np.inf), axis=1, kind="stable")
        self.n_open = open_paths.sum(axis=1)
        fans.reasons[open_paths] = NOT_CHECKED
        self.begin = np.zeros(len(centres), dtype=np.int64)
        self.block = np.full(len(centres), config.check_block, dtype=np.int64)
        clearance = config.object_clearance
        # |y| bins one voxel wide (the spacing of the voxel means), as far as a finger reaches.
        self.bin_size = samples.voxel_size
        self.gap_bins = max(
            1, math.ceil((gripper.finger_thickness + 2 * clearance) / self.bin_size)
        )
        self.n_bins = (
            math.ceil((gripper.max_opening / 2 + gripper.finger_thickness) / self.bin_size)
            + self.gap_bins
        )
        self._relative_cache: dict[int, np.ndarray] = {}

    def next_score(self, candidate: int) -> float:
        """Score of the candidate's best path not checked yet (inf: none left)."""
        k = candidate
        if self.begin[k] >= self.n_open[k]:
            return math.inf
        return float(self.scores[k, self.order[k, self.begin[k]]])

    def settle(self, every_candidate: bool = False) -> None:
        """Check blocks until no unchecked path scores below the best passing one: the lowest
        passing path is then the one checking every path would find. With
        ``every_candidate``, each candidate is checked up to its own first pass (so that each
        has its best path, for a viewer that shows them all)."""
        m = len(self.centres)
        while True:
            feasible = self.fans.reasons == FEASIBLE
            if every_candidate:
                waiting = [k for k in range(m) if not feasible[k].any()]
                nexts = [(self.next_score(k), k) for k in waiting]
                nexts = [(score, k) for score, k in nexts if math.isfinite(score)]
                if not nexts:
                    return
                self.check_block(min(nexts)[1])
                continue
            best = float(self.scores[feasible].min()) if feasible.any() else math.inf
            score, k = min((self.next_score(k), k) for k in range(m))
            if not score < best:
                return
            self.check_block(k)

    def _relative(self, k: int) -> np.ndarray:
        """(3, c) float32 voxel points relative to candidate ``k``."""
        if k not in self._relative_cache:
            self._relative_cache[k] = np.ascontiguousarray(
                (self.samples.voxel_points - self.centres[k]).T, dtype=np.float32
            )
        return self._relative_cache[k]

    def check_block(self, candidate: int) -> None:
        """Check the next block of ``candidate``'s paths (blocks double: the best-ranked paths
        often pass, and small blocks cost less)."""
        k, fans, gripper, config = candidate, self.fans, self.gripper, self.config
        clearance, fd = config.object_clearance, gripper.finger_depth
        seat_radius = gripper.max_opening / 4.0  # the snapping radius: the part near the candidate
        height = self.centres[k, 2] - self.floor
        begin = int(self.begin[k])
        paths = self.order[k, begin : min(begin + int(self.block[k]), int(self.n_open[k]))]
        self.begin[k], self.block[k] = begin + len(paths), 2 * self.block[k]
        y_axis, z_axis = fans.closing[k, paths], fans.approach[paths]
        frames = np.stack([cross(y_axis, z_axis), y_axis, z_axis], axis=1)  # (P, 3, 3)
        # One product puts every point in every path's frame: (P, 3, n).
        local = np.matmul(frames.astype(np.float32), self._relative(k))
        x, y = np.abs(local[:, 0]), np.abs(local[:, 1])
        footprint = (x <= gripper.palm_thickness / 2 + clearance) & (
            y <= gripper.palm_width / 2 + clearance
        )
        path_of, point_of = np.nonzero(footprint)  # sorted by path
        counts = np.bincount(path_of, minlength=len(paths))
        pairs = PathPoints(
            path=path_of,
            x=x[path_of, point_of],
            y=y[path_of, point_of],
            z=local[:, 2][path_of, point_of],
            starts=np.concatenate([[0], np.cumsum(counts)[:-1]]),
            nonempty=counts > 0,
        )
        in_slab = pairs.x <= gripper.finger_width / 2 + clearance
        bins = np.minimum((pairs.y * (1.0 / self.bin_size)).astype(np.int64), self.n_bins - 1)
        palm_limit = pairs.reduce(np.minimum, pairs.z, np.inf) + fd - clearance
        s = np.minimum(self.high[k, paths], palm_limit)
        grip = (
            pairs,
            in_slab,
            bins,
            self.n_bins,
            self.bin_size,
            self.gap_bins,
            gripper,
            clearance,
            config.tip_clearance,
        )
        gripped, width, finger_limit = grip_at(s, *grip)
        # Stop short of what the fingers would meet, and of the table at this opening.
        table_high = table_depth_limits(
            lowest_gripper_offset(gripper, width, y_axis, z_axis),
            z_axis[:, 2],
            self.centres[k, 2],
            floor=self.floor,
            radius=gripper.approach_distance,
        )[1]
        s_back = np.minimum(finger_limit, table_high)
        backs_off = s_back < s
        if backs_off.any():
            s = np.where(backs_off, s_back, s)
            gripped, width, finger_limit = grip_at(s, *grip)
        table_low, table_high = table_depth_limits(
            lowest_gripper_offset(gripper, width, y_axis, z_axis),
            z_axis[:, 2],
            self.centres[k, 2],
            floor=self.floor,
            radius=gripper.approach_distance,
        )
        fits = width <= gripper.max_opening
        # Seated: the fingertips pass the far side of the part near the candidate, unless
        # the table or the depth limit stops them first.
        near = (
            in_slab
            & (2.0 * pairs.y <= width[pairs.path])
            & (pairs.x**2 + pairs.y**2 + pairs.z**2 <= seat_radius**2)
        )
        far_side = np.maximum(pairs.reduce(np.maximum, np.where(near, pairs.z, 0.0), 0.0), 0.0)
        reachable = np.minimum(self.high[k, paths], table_high)
        seated = s >= np.minimum(far_side, reachable) - SEAT_TOLERANCE
        # A part lying low may reach down to the table unseen (a camera sees its top):
        # a descending grasp must bring the fingertips within table_seat of the table.
        if height <= fd / 2:
            descent = np.maximum(-z_axis[:, 2], 0.0)
            seated &= (descent <= 0.0) | (s * descent >= height - config.table_seat)
        deep_enough = s >= np.maximum(self.low[k, paths], table_low)
        off_table = s <= table_high + 1e-6
        passed = gripped & fits & deep_enough & seated & off_table & (finger_limit >= s)
        # The first check that fails names the path: the table, the palm or fingers pushing
        # the grasp too shallow, nothing to close on, too wide, or fingertips grazing.
        reason = np.where(seated, HITS_OBJECT, TOO_SHALLOW)
        reason = np.where(fits, reason, PART_TOO_WIDE)
        reason = np.where(gripped, reason, NOTHING_BETWEEN_PADS)
        reason = np.where(deep_enough, reason, HITS_OBJECT)
        reason = np.where(off_table, reason, GRIPPER_HITS_TABLE)
        fans.reasons[k, paths] = np.where(passed, FEASIBLE, reason)
        fans.depths[k, paths] = np.where(passed, s, np.nan)
        fans.widths[k, paths] = np.where(passed, width, np.nan)
