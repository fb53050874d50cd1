"""The batch commands' options come from their dataclasses: parsed with their Literal types,
turned into the trial settings, written to run.json without the options that never change a
result, and shown in ``--help`` without ``None`` placeholders."""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

import pytest
import tyro

from grasp_studio.commands.batch import (
    BEST_GUESS_FRACTION,
    NOT_RECORDED,
    ObjectSource,
    run_settings,
)
from grasp_studio.commands.simulation import TrialsConfig
from grasp_studio.commands.sweep import SweepConfig

ARGS = ["--objects", "generated:1", "--planner", "paper", "--no-denoise", "--noise", "0.3"]


def _parse(config_type: type, args: list[str]) -> object:
    return tyro.cli(config_type, args=args, config=(tyro.conf.FlagCreatePairsOff,))


def test_the_trials_options_parse_into_the_trial_settings() -> None:
    config = _parse(TrialsConfig, [*ARGS, "--graspable", "geometry", "--workers", "2"])
    assert isinstance(config, TrialsConfig)
    assert config.source == ObjectSource("generated:1")
    assert config.batch.workers == 2 and config.batch.backend == "local"
    trial = config.trial.trial_config(density=config.points.density, noise=config.points.noise)
    assert trial.planner.method == "paper" and trial.planner.graspable == "geometry"
    assert trial.denoise is None and trial.noise == 0.3 and trial.density == 1.0
    assert trial.physics.collision == "voxels" and trial.perception == "cameras"
    with pytest.raises(SystemExit):
        _parse(TrialsConfig, [*ARGS, "--planner", "clever"])  # a Literal is checked


def test_run_json_holds_what_shapes_results_and_nothing_else() -> None:
    one = _parse(TrialsConfig, [*ARGS, "--workers", "1"])
    two = _parse(TrialsConfig, [*ARGS, "--workers", "2", "--backend", "ray", "--json"])
    settings = run_settings("trials", one, [])
    assert settings == run_settings("trials", two, [])
    assert not set(settings) & NOT_RECORDED and "checkpoint" not in settings
    assert re.fullmatch(r"[0-9a-f]{64}", settings["checkpoint_sha256"])
    assert settings["planner"] == "paper" and settings["denoise"] is False
    assert settings["noise"] == 0.3 and settings["seed"] == 0 and settings["command"] == "trials"
    other_seed = run_settings("trials", _parse(TrialsConfig, [*ARGS, "--seed", "1"]), [])
    assert other_seed["seed"] == 1
    sweep = _parse(SweepConfig, ["--objects", "generated:1", "--density", "1,0.5"])
    assert isinstance(sweep, SweepConfig) and sweep.settings() == [
        ("density", 1.0),
        ("density", 0.5),
        ("noise", 0.0),
        ("noise", 0.3),
        ("noise", 0.6),
        ("noise", 0.9),
    ]
    assert run_settings("sweep", sweep, [])["density"] == "1,0.5"


def test_the_learned_planner_records_its_success_model(tmp_path: Path) -> None:
    from grasp_studio.planner import PlannerConfig, success_model_path

    shipped = success_model_path(PlannerConfig())
    learned = _parse(TrialsConfig, ["--objects", "generated:1", "--planner", "learned"])
    assert (
        run_settings("trials", learned, [])["success_model_sha256"]
        == hashlib.sha256(shipped.read_bytes()).hexdigest()
    )
    other = tmp_path / "other.safetensors"
    other.write_bytes(shipped.read_bytes() + b" ")
    chosen = _parse(
        TrialsConfig,
        ["--objects", "generated:1", "--planner", "learned", "--success-model", str(other)],
    )
    assert isinstance(chosen, TrialsConfig)
    assert chosen.trial.trial_config(density=1, noise=0).planner.success_model == str(other)
    assert (
        run_settings("trials", chosen, [])["success_model_sha256"]
        == hashlib.sha256(other.read_bytes()).hexdigest()
    )
    # Other planners never read a success model, so their runs do not depend on one.
    assert "success_model_sha256" not in run_settings("trials", _parse(TrialsConfig, ARGS), [])


def test_the_shared_defaults_agree_with_the_stages() -> None:
    from grasp_studio.pipeline import BEST_GUESS_FRACTION as PIPELINE_FRACTION
    from grasp_studio.simulation import TrialConfig

    assert BEST_GUESS_FRACTION == PIPELINE_FRACTION
    default = TrialsConfig(ObjectSource("generated:1"))
    trial = default.trial.trial_config(density=1.0, noise=0.0)
    plain = TrialConfig()
    assert dataclasses.replace(trial, denoise=plain.denoise) == plain
    assert trial.denoise == plain.denoise


@pytest.mark.parametrize(
    "command",
    [
        "trials",
        "sweep",
        "train",
        "eval",
        "app",
        "data download",
        "data where",
        "objects generate",
        "objects info",
    ],
)
def test_help_shows_no_none_placeholders(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    from grasp_studio.cli import main

    with pytest.raises(SystemExit) as caught:
        main([*command.split(), "--help"])
    assert caught.value.code == 0
    text = capsys.readouterr().out
    assert "{None" not in text and "None}" not in text and "(default: None)" not in text
    # Each option's block of lines: a --no-x flag must not read "(default: True)".
    blocks = re.split(r"\n(?=\W*--[a-z])", text)
    for block in blocks:
        if re.match(r"\W*--no-", block):
            assert "(default: True)" not in " ".join(block.split()), block
    assert command not in ("trials", "sweep") or any("--no-denoise" in b for b in blocks)
