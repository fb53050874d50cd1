"""Interrupted batches lose nothing: trials stream to OUT/trials.jsonl as they end, Ctrl-C
stops cleanly (exit 130, summary.json of what finished, no worker left), and --resume completes
the run with the results of an uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import trimesh

from grasp_studio.errors import GraspStudioError
from grasp_studio.objects import GraspObject
from grasp_studio.simulation import BatchConfig, TrialConfig, result_from_record, run_trials
from grasp_studio.simulation.trial_log import TrialLog
from tests.conftest import RESUNET_CHECKPOINT

needs_checkpoint = pytest.mark.skipif(
    not RESUNET_CHECKPOINT.is_file(), reason="no trained checkpoint"
)
QUICK = TrialConfig(perception="complete", shake=False, record_replay=False)


def _box(name: str, width: float) -> GraspObject:
    mesh = trimesh.creation.box([width, width, 0.08])
    mesh.apply_translation([0.0, 0.0, 0.04])
    return GraspObject(name, "box", mesh, None, None, None, 0.08, "test")


def _outcomes(results: list) -> list[tuple]:
    return [
        (
            r.object_name,
            r.seed,
            r.success,
            r.failure_mode,
            None if r.grasp is None else tuple(r.grasp.position.round(9)),
        )
        for r in results
    ]


@needs_checkpoint
def test_a_stopped_batch_keeps_what_finished_and_resumes_to_the_same_results() -> None:
    objects = [_box("narrow", 0.03), _box("wide", 0.05)]
    batch = BatchConfig(trials_per_object=1, seed=3)
    whole = run_trials(objects, RESUNET_CHECKPOINT, QUICK, batch)
    stop = threading.Event()
    streamed = []

    def stop_after_one(result: object) -> None:
        streamed.append(result)
        stop.set()

    stopped = run_trials(
        objects, RESUNET_CHECKPOINT, QUICK, batch, progress=stop_after_one, stop=stop
    )
    assert stopped.interrupted and stopped.n_trials == 1 and stopped.n_planned == 2
    assert stopped.to_dict()["interrupted"] and stopped.to_dict()["n_planned"] == 2
    # Resumed from the trials log's records, as the command does.
    records = [json.loads(r.to_json()) for r in stopped.results]
    completed = {n: result_from_record(r) for n, r in enumerate(records)}
    rerun = []
    resumed = run_trials(
        objects, RESUNET_CHECKPOINT, QUICK, batch, completed=completed, progress=rerun.append
    )
    assert len(rerun) == 1 and not resumed.interrupted
    assert _outcomes(resumed.results) == _outcomes(whole.results)
    keys = ("success_rate", "per_category", "failure_modes", "best_guess", "n_trials")
    assert {k: resumed.to_dict()[k] for k in keys} == {k: whole.to_dict()[k] for k in keys}


def test_the_log_refuses_an_earlier_run_without_resume_and_other_settings(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with TrialLog(out, {"seed": 0}, resume=False) as log:
        log.write({"seed": 0, "object_name": "a"})
    with pytest.raises(GraspStudioError, match="--resume to complete it"):
        TrialLog(out, {"seed": 0}, resume=False)
    with pytest.raises(GraspStudioError, match=r"other settings \(seed 0 → 1\)"):
        TrialLog(out, {"seed": 1}, resume=True)
    (tmp_path / "file").write_text("")
    with pytest.raises(GraspStudioError, match="is a file, not a folder"):
        TrialLog(tmp_path / "file", {}, resume=False)


def test_a_line_torn_by_a_kill_is_dropped_on_resume(tmp_path: Path) -> None:
    from tests.test_folder_lock import _record

    out = tmp_path / "out"
    with TrialLog(out, {}, resume=False) as log:
        log.write(_record(0))
        log.write(_record(1))
    path = out / "trials.jsonl"
    path.write_text(path.read_text() + '{"seed": 2, "obj')  # killed mid-line
    with TrialLog(out, {}, resume=True) as log:
        assert [r["seed"] for r in log.records] == [0, 1]
        log.write(_record(2))
    lines = path.read_text().splitlines()
    assert [json.loads(line)["seed"] for line in lines] == [0, 1, 2]
    path.write_text(f"{lines[0]}\nnot json\n{lines[2]}\n")
    with pytest.raises(GraspStudioError, match="line 2 is not a trial record"):
        TrialLog(out, {}, resume=True)


def _children_of(pid: int) -> list[str]:
    """Live processes (not zombies) whose process group is ``pid``'s."""
    table = subprocess.run(
        ["ps", "-eo", "pgid=,stat=,args="], capture_output=True, text=True, check=True
    ).stdout
    return [
        line
        for line in table.splitlines()
        if line.split()[0] == str(pid) and not line.split()[1].startswith("Z")
    ]


def _interrupt_after_first_trial(args: list[str], log: Path) -> subprocess.CompletedProcess:
    """Run ``grasp-studio ARGS`` in its own session and Ctrl-C it as a terminal would (SIGINT
    to its whole process group) once the first trial is in the log."""
    process = subprocess.Popen(
        [sys.executable, "-m", "grasp_studio", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 400
    while not (log.is_file() and log.read_text().count("\n") >= 1):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no trial finished"
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    time.sleep(1.0)
    assert _children_of(process.pid) == [], "worker processes outlived the command"
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def _trial_records(path: Path) -> list[dict]:
    records = [json.loads(line) for line in path.read_text().splitlines()]
    for record in records:  # everything but the clocks
        record.pop("timings")
        if record["plan"] is not None:
            record["plan"].pop("timings")
    return sorted(records, key=lambda r: r["seed"])


@needs_checkpoint
@pytest.mark.parametrize("backend", ["local", pytest.param("ray", marks=pytest.mark.slow)])
def test_ctrl_c_stops_cleanly_and_resume_completes_the_run(tmp_path: Path, backend: str) -> None:
    if backend == "ray":
        pytest.importorskip("ray")
    objects = tmp_path / "objects"
    objects.mkdir()
    for name, width in (("narrow", 0.03), ("wide", 0.05)):
        mesh = trimesh.creation.box([width, width, 0.08])
        mesh.export(objects / f"{name}.obj")
    common = ["trials", "--objects", str(objects), "--perception", "complete", "--seed", "5"]
    # 12 trials on 2 workers: on a quiet machine a trial takes well under a second, so several
    # must still be waiting when the Ctrl-C after the first one arrives.
    common += ["--trials-per-object", "6"]
    out = tmp_path / "out"
    stopped = _interrupt_after_first_trial(
        [*common, "--out", str(out), "--workers", "2", "--backend", backend],
        out / "trials.jsonl",
    )
    assert stopped.returncode == 130, stopped.stderr
    assert "Traceback" not in stopped.stderr and "interrupted:" in stopped.stderr
    finished = (out / "trials.jsonl").read_text().splitlines()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["n_planned"] == 12
    assert 1 <= summary["n_trials"] == len(finished) < 12
    resumed = subprocess.run(
        [sys.executable, "-m", "grasp_studio", *common, "--out", str(out), "--resume"],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "trials.jsonl").read_text().splitlines()[: len(finished)] == finished
    whole = tmp_path / "whole"
    uninterrupted = subprocess.run(
        [sys.executable, "-m", "grasp_studio", *common, "--out", str(whole)],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert uninterrupted.returncode == 0, uninterrupted.stderr
    assert _trial_records(out / "trials.jsonl") == _trial_records(whole / "trials.jsonl")
    resumed_summary = json.loads((out / "summary.json").read_text())
    whole_summary = json.loads((whole / "summary.json").read_text())
    for key in ("success_rate", "per_category", "failure_modes", "best_guess", "n_trials"):
        assert resumed_summary[key] == whole_summary[key], key
    assert not resumed_summary["interrupted"]
