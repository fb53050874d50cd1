"""One writer per output folder, and a resume that takes only this run's records."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.cli import main
from grasp_studio.errors import GraspStudioError
from grasp_studio.folder_lock import FolderBusyError, FolderLock
from grasp_studio.objects import generate_object
from grasp_studio.simulation.trial_log import TrialLog, objects_digest

HOLD = """
import sys, time
from grasp_studio.folder_lock import FolderLock
lock = FolderLock(sys.argv[1], "trials")
print("held", flush=True)
sys.stdin.read()
"""


def test_a_second_run_on_a_held_folder_is_refused_naming_the_holder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline() == b"held\n"
        for command in (["trials", "--objects", "generated:1"], ["sweep", "--objects", "x"]):
            with pytest.raises(SystemExit) as caught:
                main([*command, "--out", str(out)])
            errors = capsys.readouterr().err.strip().splitlines()
            assert caught.value.code == 2 and len(errors) == 1, errors
            assert f"in use by another run (trials, pid {holder.pid} on " in errors[0]
        # A run that passed the first check before the holder started: its log refuses it.
        with pytest.raises(FolderBusyError, match=f"pid {holder.pid} on "):
            TrialLog(out, {"command": "trials"}, resume=False)
        assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing else written
    finally:
        holder.communicate(b"")
    # Its holder gone (the lock file and the folder it created with it), the folder is free;
    # within one process the lock is re-entrant.
    assert not out.exists()
    with FolderLock(out, "trials"), FolderLock(out, "sweep"):
        assert (out / ".lock").is_file()
    assert not out.exists()


def _record(seed: int, **changes: object) -> dict[str, object]:
    record: dict[str, object] = {
        "object_name": "mug-0000",
        "category": "mug",
        "seed": seed,
        "success": True,
        "failure_mode": None,
        "grasp": None,
        "placement": {"x": 0.0},
        "n_points": 10,
        "timings": {"plan": 0.1},
    }
    return {**record, **changes}


def test_resume_takes_only_well_typed_records_of_this_run(tmp_path: Path) -> None:
    settings = {"command": "trials", "checkpoint_sha256": "aa", "planner": "improved"}
    with TrialLog(tmp_path, settings, resume=False) as log:
        log.write(_record(1))
        log.write(_record(2))
    path = tmp_path / "trials.jsonl"
    good = path.read_text()
    with TrialLog(tmp_path, settings, resume=True) as log:
        assert [r["seed"] for r in log.records] == [1, 2]
    # A torn last line is dropped (and the file repaired); a damaged one before it is not.
    path.write_text(good + good.splitlines()[0][:20])
    with TrialLog(tmp_path, settings, resume=True) as log:
        assert len(log.records) == 2
    assert path.read_text() == good

    stamp = json.loads(good.splitlines()[0])["run"]
    for bad, words in [
        (_record(3, success="maybe", run=stamp), "'success' is 'maybe'"),
        (_record(True, run=stamp), "'seed' is True"),
        (_record(3, timings={"plan": "fast"}, run=stamp), "not a number"),
        (_record(3, run="another run"), "written by another run"),
        (_record(3), "not stamped"),
    ]:
        path.write_text(good + json.dumps(bad) + "\n")
        with pytest.raises(GraspStudioError, match="line 3 is not a trial of this run") as info:
            TrialLog(tmp_path, settings, resume=True)
        assert words in str(info.value)
    # Another checkpoint's settings: refused before any record is read.
    path.write_text(good)
    with pytest.raises(GraspStudioError, match="checkpoint_sha256"):
        TrialLog(tmp_path, {**settings, "checkpoint_sha256": "bb"}, resume=True)

    # Objects are matched by content, not by where they were loaded from.
    mug, cup = generate_object("mug", 0), generate_object("cup", 0)
    moved = generate_object("mug", 0)
    moved.source = "/elsewhere/mug.obj"
    assert objects_digest([mug, cup]) == objects_digest([moved, cup])
    relabelled = generate_object("mug", 0)
    assert relabelled.face_labels is not None
    relabelled.face_labels = ~np.asarray(relabelled.face_labels)
    assert objects_digest([relabelled, cup]) != objects_digest([mug, cup])
    assert objects_digest([cup, mug]) != objects_digest([mug, cup])
    assert FolderBusyError.__mro__[1] is GraspStudioError
