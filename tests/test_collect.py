"""Collecting grasp outcomes: determinism, resuming, and the saved world standing in for a
fresh trial."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.commands.grasps import CollectOptions, collect
from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import Grasp
from grasp_studio.objects import generate_object
from grasp_studio.predict import Predictor
from grasp_studio.simulation import run_trial
from grasp_studio.simulation.collect import (
    CANDIDATE_KINDS,
    CollectConfig,
    collect_scene,
)
from grasp_studio.simulation.outcome import FAILURE_MODES

from .conftest import RESUNET_CHECKPOINT

# Few candidates, some of them perturbed or rejected by the clearance check (so that some fail).
SMALL = CollectConfig(candidates=4, scenes_per_object=1, degraded=0.0, not_clear=0.25)


def _options(out: Path, *, resume: bool = False) -> CollectOptions:
    return CollectOptions(objects=("generated:1",), out=out, collect=SMALL, limit=2, resume=resume)


def _shards(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    shards = {}
    for path in sorted((folder / "scenes").glob("*.npz")):
        with np.load(path) as archive:
            shards[path.name] = {k: archive[k] for k in archive.files}
    return shards


def test_collection_is_deterministic_and_resumes_to_the_same_files(tmp_path: Path) -> None:
    collect(_options(tmp_path / "whole"))
    lines = (tmp_path / "whole" / "trials.jsonl").read_text().splitlines()
    assert [json.loads(line)["scene"] for line in lines] == [0, 1]
    records = [json.loads(line) for line in lines]
    assert sum(r["n_candidates"] for r in records) == 8
    whole = _shards(tmp_path / "whole")
    kinds = np.concatenate([s["kind"] for s in whole.values()])
    assert kinds[0] == CANDIDATE_KINDS.index("improved_choice")
    assert set(kinds.tolist()) > {0}

    # Interrupted after the first scene, with the second line torn by the kill: resuming
    # runs the second scene again, which must come out as it did.
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "whole", cut)
    (cut / "trials.jsonl").write_text(lines[0] + "\n" + lines[1][:25])
    (cut / "scenes" / "scene-000001.npz").unlink()
    with pytest.raises(GraspStudioError, match="--resume"):
        collect(_options(cut))
    collect(_options(cut, resume=True))
    assert (cut / "trials.jsonl").read_text().splitlines() == lines
    resumed = _shards(cut)
    assert resumed.keys() == whole.keys()
    for name, arrays in whole.items():
        for key, array in arrays.items():
            np.testing.assert_array_equal(resumed[name][key], array, err_msg=f"{name} {key}")


def test_restored_world_gives_the_fresh_trials_outcome() -> None:
    """Each candidate, executed in the scene's restored world, ends as a fresh trial of the
    same seed executing that grasp ends."""
    obj = generate_object("mug", 1)
    predictor = Predictor.from_checkpoint(RESUNET_CHECKPOINT)
    config = CollectConfig(candidates=4, degraded=0.0, not_clear=0.25, perturbed=0.5)
    seed = 4
    scene = collect_scene(obj, predictor, seed, config)
    arrays = scene.arrays
    assert len(arrays["success"]) == 4
    trial = config.trial_config(seed)
    outcomes = []
    for j in range(4):
        grasp = Grasp(
            position=arrays["position"][j],
            approach=arrays["approach"][j],
            closing=arrays["closing"][j],
            width=float(arrays["width"][j]),
        )
        fresh = run_trial(obj, None, seed=seed, config=trial, grasp=grasp)
        code = 0 if fresh.failure_mode is None else FAILURE_MODES.index(fresh.failure_mode) + 1
        outcomes.append(code)
    assert outcomes == arrays["failure"].tolist()
