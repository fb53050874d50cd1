"""The studio's Predict view with the learned planner: paths coloured by predicted success,
the chosen grasp's P(success), the top candidates (in-process viser, synthetic client)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch

from grasp_studio.planner import learned
from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.server import Studio, StudioConfig
from grasp_studio.studio.success_view import BY_SUCCESS, FAN_COLOURINGS
from grasp_studio.studio.view import ClientView
from grasp_studio.success import SuccessInfo, SuccessNet, save_success_model
from tests.studio_client import offline_client

from .test_studio_app import make_checkpoint


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    folder = tmp_path_factory.mktemp("studio")
    torch.manual_seed(2)
    net = SuccessNet()
    for parameter in net.parameters():
        torch.nn.init.normal_(parameter, std=0.3)
    model = save_success_model(folder / "success.safetensors", net, SuccessInfo())
    patch = pytest.MonkeyPatch()
    patch.setattr(learned, "success_model_path", lambda config: model)
    registry = NetworkRegistry(
        {"Res-U-Net": make_checkpoint(folder / "r.safetensors", "resunet", 0)}
    )
    config = StudioConfig(
        objects_dir=folder / "objects",
        checkpoint_dir=folder,
        labels_dir=folder / "labels",
        port=0,
        point_count=6000,
    )
    studio = Studio(config, registry=registry)
    yield studio
    studio.stop()
    patch.undo()


@pytest.fixture
def view(studio: Studio) -> Iterator[ClientView]:
    client_id = max(studio.views, default=100) + 1
    view = ClientView(studio, offline_client(studio.server, client_id))
    studio.views[client_id] = view
    view.start()
    assert view.wait_applied(view.session.generation)
    yield view
    view.close()
    studio.views.pop(client_id, None)


def _top_paths(view: ClientView, candidate: int) -> list[int]:
    plan = view.session.result.plan
    top = view.client.scene.get_handle_by_name(f"/plan/fans/{candidate}/top")
    length = np.linalg.norm(top.points[0, 0] - top.points[0, 1])
    starts = plan.centroids[candidate] - length * plan.approach_directions
    return sorted(int(np.argmin(np.linalg.norm(starts - p, axis=1))) for p in top.points[:, 0])


def test_predict_view_shows_predicted_success(view: ClientView) -> None:
    g = view.gui
    assert tuple(g.fan_colour.options) == FAN_COLOURINGS
    g.plan_from.value = "Painted labels"
    g.planner.value = "learned"
    assert view.wait_applied(view.session.generation)
    plan = view.session.result.plan
    assert plan is not None and plan.method == "learned"
    c, p = plan.chosen_candidate, plan.chosen_path
    chosen = plan.success[c, p]
    assert np.isfinite(chosen)
    assert f"chosen grasp **{chosen:.2f}**" in g.plan_info.content
    table = g.top_candidates.content
    assert "Top candidates" in table and "★" in table
    assert f"| ★ | {c} | {p} | {chosen:.2f} |" in table
    # The fans by the paper's score, then by predicted success: the bold paths are the
    # best-ranked ones of each colouring.
    by_score = _top_paths(view, c)
    feasible = np.flatnonzero(plan.feasible[c])
    assert by_score == sorted(feasible[np.argsort(plan.scores[c, feasible])][: len(by_score)])
    g.fan_colour.value = BY_SUCCESS
    scored = np.flatnonzero(np.isfinite(plan.success[c]) & plan.feasible[c])
    by_success = _top_paths(view, c)
    best = scored[np.argsort(-plan.success[c, scored], kind="stable")][: len(by_success)]
    assert by_success == sorted(best.tolist())
    colors = view.client.scene.get_handle_by_name(f"/plan/fans/{c}/top").colors
    assert colors[..., 1].mean() > colors[..., 0].mean() or chosen < 0.5  # green = likely
    # Run grasp executes the chosen grasp.
    assert view.plan_view.picked_grasp() is plan.grasp
    # The other planners have no predicted success: the view says nothing of it.
    g.planner.value = "improved"
    assert view.wait_applied(view.session.generation)
    assert view.session.result.plan.method == "improved"
    assert "P(success)" not in g.plan_info.content and g.top_candidates.content == ""
    g.fan_colour.value = FAN_COLOURINGS[0]
    g.plan_from.value = "Predicted voxels"
    assert view.wait_applied(view.session.generation)
