"""The learned planner in the Predict view: paths coloured by predicted success, the chosen
grasp's P(success) and the best-ranked candidates with their numbers.

Only a plan of the learned method (``GraspPlan.success`` filled) has predicted success; for
the others the paper's score colours the paths whatever the choice.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Values of the Predict panel's "Colour paths by" dropdown.
FAN_COLOURINGS: tuple[str, ...] = ("paper score", "predicted success")
BY_SUCCESS = FAN_COLOURINGS[1]
# 1 − P(success) on a reversed red-yellow-green map: likely grasps green, unlikely red.
SUCCESS_COLORMAP = "RdYlGn_r"
TOP_CANDIDATES = 5


def has_success(plan: Any) -> bool:
    """Whether the plan carries predicted success (the learned method's)."""
    success = getattr(plan, "success", None)
    return success is not None and np.size(success) > 0


def fan_values(plan: Any, candidate: int, colouring: str) -> tuple[np.ndarray, np.ndarray, bool]:
    """What one fan is coloured and ranked by: ``(values (low = best), feasible, by success)``.

    By success the values are 1 − P(success) and only the scored paths count as feasible
    (the learned method chooses among them); otherwise the paper's scores and feasibility.
    """
    if colouring == BY_SUCCESS and has_success(plan):
        success = np.asarray(plan.success[candidate], dtype=np.float64)
        return 1.0 - success, np.isfinite(success) & plan.feasible[candidate], True
    return plan.scores[candidate], plan.feasible[candidate], False


def success_note(plan: Any, candidate: int) -> str:
    """The panel's line on the picked candidate's predicted success ('' without any)."""
    if not has_success(plan):
        return ""
    path = int(plan.best_paths[candidate])
    value = plan.success[candidate, path] if path >= 0 else np.nan
    chosen = plan.success[plan.chosen_candidate, plan.chosen_path]

    def shown(p: float) -> str:
        return f"{p:.2f}" if np.isfinite(p) else "not scored"

    return (
        f"  \n**P(success)** chosen grasp **{shown(chosen)}** · candidate {candidate}: "
        f"{shown(value)} · "
        f"{int(np.isfinite(plan.success).sum())} paths scored"
    )


def top_candidates_table(plan: Any, count: int = TOP_CANDIDATES) -> str:
    """Markdown table of the best-ranked scored paths still feasible: P, score, grasp numbers."""
    if not has_success(plan):
        return ""
    ranked = np.where(plan.feasible, plan.success, np.nan)
    pairs = np.argwhere(np.isfinite(ranked))
    if not len(pairs):
        return ""
    order = np.argsort(-ranked[pairs[:, 0], pairs[:, 1]], kind="stable")[:count]
    rows = [
        "| | cand. | path | P(success) | score | opening mm | depth mm | approach ° |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c, p in pairs[order].tolist():
        mark = "★" if (c, p) == (plan.chosen_candidate, plan.chosen_path) else ""
        down = np.degrees(np.arccos(np.clip(-plan.approach_directions[p, 2], -1.0, 1.0)))
        rows.append(
            f"| {mark} | {c} | {p} | {plan.success[c, p]:.2f} | {plan.scores[c, p]:.1f} | "
            f"{plan.widths[c, p] * 1e3:.0f} | {plan.depths[c, p] * 1e3:.0f} | {down:.0f} |"
        )
    return "**Top candidates** (approach ° from straight down)\n\n" + "\n".join(rows)
