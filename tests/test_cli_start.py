"""The command line answers ``--help`` without importing the heavy stages."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from grasp_studio.cli import COMMANDS, command_function

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "pybullet", "viser", "sklearn", "trimesh")

# Run in a fresh interpreter: in this one, other tests have imported everything already.
PROBE = """
import contextlib, io, json, sys
from grasp_studio.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        main(sys.argv[1:])
    except SystemExit as stop:
        assert stop.code in (0, None), stop.code
print(json.dumps({"modules": sorted(sys.modules), "help": out.getvalue()}))
"""


def _probe(*args: str) -> dict[str, object]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        check=True,
    )
    result: dict[str, object] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.parametrize("args", [("--help",), ("plan", "--help"), ("bench", "--help")])
def test_help_imports_no_heavy_module(args: tuple[str, ...]) -> None:
    result = _probe(*args)
    modules = result["modules"]
    assert isinstance(modules, list)
    loaded = [name for name in HEAVY if name in modules]
    assert loaded == [], f"--help imported {loaded}"
    assert "usage: grasp-studio" in str(result["help"])


def test_top_level_help_lists_every_command_by_its_docstring() -> None:
    text = str(_probe("--help")["help"])
    for name, command in COMMANDS.items():
        function = command_function(name)
        assert function.__doc__ is not None
        first_paragraph = " ".join(function.__doc__.split("\n\n")[0].split())
        assert command.summary == first_paragraph, name
        assert f"  {name}  " in text


def test_unknown_command_is_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    from grasp_studio.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["plna", "x.obj"])
    assert stop.value.code == 2
    assert "error: unknown command 'plna'" in capsys.readouterr().err
