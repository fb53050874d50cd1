"""The ``regions`` clustering's merge rules, the order a decision plans segments in, and the
body a clearing attempt is judged on."""

from __future__ import annotations

import numpy as np

from grasp_studio.grasp import FRANKA_LIKE, Grasp
from grasp_studio.segmentation import CellGraph, SegmentationConfig, _components, merged_regions
from grasp_studio.simulation.clutter_decision import Decision, SegmentOption
from grasp_studio.simulation.clutter_round import _target_of


def _chain(first: int, n: int) -> tuple[list[int], list[int]]:
    """Cells ``first … first + n - 1`` in a row, each touching the next."""
    return list(range(first, first + n - 1)), list(range(first + 1, first + n))


def _graph(pairs: list[tuple[int, int, bool, bool]], n: int) -> CellGraph:
    """A cell graph of ``n`` cells (one point each) from ``(a, b, joined, strong)`` pairs."""
    a, b, joined, strong = (np.array(column) for column in zip(*pairs, strict=True))
    return CellGraph(
        cell_of=np.arange(n),
        n=n,
        a=a.astype(np.int64),
        b=b.astype(np.int64),
        joined=joined.astype(bool),
        strong=strong.astype(bool),
    )


def _two_objects_and_a_bridge() -> tuple[CellGraph, SegmentationConfig]:
    """Objects A (cells 0–49) and B (50–99), each one smooth patch, meeting in a crease of 10
    touching pairs of which one looks convex; cell 100, a lone patch, touches A by 2 joined
    pairs and B by 1."""
    pairs: list[tuple[int, int, bool, bool]] = []
    for first in (0, 50):
        a, b = _chain(first, 50)
        pairs += [(i, j, True, True) for i, j in zip(a, b, strict=True)]
    pairs += [(i, 50 + i, i == 0, False) for i in range(10)]
    pairs += [(100, 48, True, False), (100, 49, True, False), (100, 99, True, False)]
    config = SegmentationConfig(small_region=8, small_segment=40, boundary_vote=0.85)
    return _graph(pairs, 101), config


def test_one_convex_looking_pair_along_a_crease_does_not_join_two_objects() -> None:
    graph, config = _two_objects_and_a_bridge()
    segment = merged_regions(graph, config)
    assert len(set(segment[:50])) == 1 and len(set(segment[50:100])) == 1
    assert segment[0] != segment[50]
    # The lone patch joins the neighbour it shares the most joined pairs with, and only it.
    assert segment[100] == segment[0]
    # The convex rule's chain of joined pairs links them all.
    chained = _components(graph.n, graph.a[graph.joined], graph.b[graph.joined])
    assert len(set(chained)) == 1


def test_a_boundary_that_is_mostly_convex_merges_two_patches() -> None:
    graph, config = _two_objects_and_a_bridge()
    # The same crease, now with 9 of its 10 pairs convex: one object's two faces.
    convex = graph.joined.copy()
    convex[98:108] = np.arange(10) != 3
    mostly = CellGraph(graph.cell_of, graph.n, graph.a, graph.b, convex, graph.strong)
    segment = merged_regions(mostly, config)
    assert len(set(segment)) == 1


def test_a_small_segment_joins_the_neighbour_it_touches_most() -> None:
    # A patch of 5 cells behind a concave crease of 10 pairs (none convex) from a 60-cell
    # patch, and by 2 pairs from a 50-cell one: too few convex pairs to merge by the vote, but
    # a segment of fewer than small_segment cells.
    pairs = [(i, j, True, True) for i, j in zip(*_chain(0, 60), strict=True)]
    pairs += [(i, j, True, True) for i, j in zip(*_chain(60, 5), strict=True)]
    pairs += [(i, j, True, True) for i, j in zip(*_chain(65, 50), strict=True)]
    pairs += [(60 + i % 5, i, False, False) for i in range(10)]
    pairs += [(64, 65, False, False), (63, 66, False, False)]
    graph = _graph(pairs, 115)
    alone = merged_regions(graph, SegmentationConfig(small_region=1, small_segment=1))
    assert len({alone[0], alone[60], alone[65]}) == 3
    joined = merged_regions(graph, SegmentationConfig(small_region=1, small_segment=40))
    assert joined[60] == joined[0] and joined[65] != joined[0]


def test_an_attempt_is_judged_on_the_body_between_the_finger_pads() -> None:
    rng = np.random.default_rng(0)
    # One segment of two bodies: 7 (300 points, off to the side) and 3 (200, at the grasp).
    seven = rng.uniform([0.05, -0.02, 0.0], [0.09, 0.02, 0.04], (300, 3))
    three = rng.uniform([-0.015, -0.015, 0.0], [0.015, 0.015, 0.04], (200, 3))
    points = np.concatenate([seven, three])
    ids = np.repeat([7, 3], [300, 200])
    labels = np.zeros(len(points), dtype=np.int64)
    # Straight down, fingertips 1 cm above the table: the pads span z 1–6 cm.
    down = Grasp.from_directions(
        np.array([0.0, 0.0, 0.01]), np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]), 0.05
    )
    option = SegmentOption(
        segment=0,
        n_points=len(points),
        grasp=down,
        clearance=0.03,
        reason="",
        rejected={},
        source="fallback",
        top_z=0.04,
    )
    decision = Decision(points, labels, [option], 0, "", {})
    assert _target_of(decision, ids, FRANKA_LIKE) == 3
    # Nothing between the pads: the body most of the segment's points belong to.
    above = down.position + np.array([0.0, 0.0, 0.2])
    option.grasp = Grasp(above, down.approach, down.closing, 0.05)
    assert _target_of(decision, ids, FRANKA_LIKE) == 7


def test_segments_are_planned_highest_first_and_small_ones_last() -> None:
    from grasp_studio.simulation.clutter_decision import _segment_order

    rng = np.random.default_rng(1)
    # Segment 0: 400 points up to 5 cm; 1: 100 points up to 12 cm; 2: 300 points up to 9 cm.
    tops = (0.05, 0.12, 0.09)
    counts = (400, 100, 300)
    boxes = zip(tops, counts, strict=True)
    points = np.concatenate([rng.uniform([0, 0, 0], [0.05, 0.05, t], (n, 3)) for t, n in boxes])
    for k, top in enumerate(tops):
        points[sum(counts[:k]), 2] = top
    labels = np.repeat([0, 1, 2], counts)
    assert _segment_order(points, labels, 3, defer_below=0) == [1, 2, 0]
    assert _segment_order(points, labels, 3, defer_below=150) == [2, 0, 1]
