"""Bad paths for every command that takes one: one ``error:`` line, exit status 2, no
traceback, nothing written. Each case is what a new user might type."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
import torch

from grasp_studio.checkpoints import CheckpointInfo, save_checkpoint
from grasp_studio.cli import main
from grasp_studio.networks import build_network
from tests.conftest import make_rod_model, write_dataset_zip


@pytest.fixture(scope="module")
def paths(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Named bad (and a few good) paths, built once."""
    root = tmp_path_factory.mktemp("bad")
    made = {
        "missing": root / "missing.obj",
        "folder": root / "folder",
        "empty": root / "empty.obj",
        "garbage": root / "garbage.bin",
        "file": root / "file.txt",
        "under_file": root / "file.txt" / "child",
        "pickled": root / "pickled.safetensors",
        "truncated": root / "truncated.safetensors",
        "good_checkpoint": root / "good.safetensors",
        "data": root / "dataset.zip",
        "mesh": root / "box.obj",
    }
    made["folder"].mkdir()
    made["empty"].write_bytes(b"")
    made["garbage"].write_bytes(bytes(range(256)) * 8)
    made["file"].write_text("not a folder\n")
    torch.save({"weight": torch.zeros(3)}, made["pickled"])
    model = build_network("unet", base_width=4, levels=2)
    good = save_checkpoint(made["good_checkpoint"], model, CheckpointInfo("unet", 4, 2))
    made["truncated"].write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    import numpy as np

    occupancy, graspable = make_rod_model(np.random.default_rng(0))
    write_dataset_zip(made["data"], {"mug": (occupancy[None], graspable[None])})
    import trimesh

    trimesh.creation.box([0.04, 0.04, 0.08]).export(made["mesh"])
    return made


# (command line with {name} placeholders, words the one error line must hold)
CASES = [
    ("plan {missing}", "no such file"),
    ("plan {folder}", "not a file"),
    ("plan {empty}", "empty"),
    ("plan {garbage}", "unknown format"),
    ("plan {mesh} --checkpoint {missing}", "no such checkpoint"),
    ("plan {mesh} --checkpoint {folder}", "no such checkpoint"),
    ("plan {mesh} --checkpoint {garbage}", "safetensors"),
    ("plan {mesh} --checkpoint {pickled}", "safetensors"),
    ("plan {mesh} --checkpoint {truncated}", "truncated"),
    ("trials --objects {missing}", "no such file"),
    ("trials --objects {empty}", "empty"),
    ("trials --objects {garbage}", "unknown format"),
    ("trials --objects {folder}", "no objects"),
    ("trials --objects {mesh} --checkpoint {pickled}", "safetensors"),
    ("trials --objects {mesh} --checkpoint {truncated}", "truncated"),
    ("trials --objects {mesh} --out {file}", "is a file"),
    ("trials --objects {mesh} --out {under_file}", "file.txt"),
    ("trials --objects {mesh} --resume", "--resume needs the --out"),
    ("sweep --objects {missing}", "no such file"),
    ("sweep --objects {mesh} --checkpoint {garbage}", "safetensors"),
    ("sweep --objects {mesh} --out {file}", "is a file"),
    ("eval --checkpoint {missing} --data {data}", "no such checkpoint"),
    ("eval --checkpoint {pickled} --data {data}", "safetensors"),
    ("eval --checkpoint {good_checkpoint} --data {missing}", "no such file"),
    ("eval --checkpoint {good_checkpoint} --data {folder}", "no *_point_cloud_models.npy"),
    ("eval --checkpoint {good_checkpoint} --data {garbage}", "not a zip file"),
    ("eval --checkpoint {good_checkpoint} --data {empty}", "not a zip file"),
    ("train --data {missing} --out {folder}/net", "no such file"),
    ("train --data {garbage} --out {folder}/net", "not a zip file"),
    ("train --data {empty} --out {folder}/net", "not a zip file"),
    ("train --data {data} --out {folder}/net --init-from {pickled}", "safetensors"),
    ("objects info {missing}", "no such file"),
    ("objects info {garbage}", "unknown format"),
    ("objects info {folder}", "no object files"),
    ("objects generate --out {file} --categories mug --per-category 1", "file.txt"),
    ("objects export --inputs {missing} --out {folder} --category mug", "no such file"),
    ("objects export --inputs {mesh} --out {folder} --category mug", "no label file"),
    ("app --objects {missing}", "not a folder"),
    ("app --objects {file}", "not a folder"),
    ("app --objects {folder} --checkpoint {missing}", "no such checkpoint"),
    ("app --objects {folder} --checkpoint {truncated}", "truncated"),
    ("app --objects {folder} --checkpoint {pickled}", "safetensors"),
    ("app --objects {folder} --checkpoint {folder}", "no such checkpoint"),
    ("app --objects {folder} --checkpoints {file}", "not a folder"),
    ("app --objects {folder} --labels-dir {file}", "is a file"),
    ("finetune --labels {missing}", "missing.obj"),
    ("finetune --labels {file}", "file.txt"),
    ("finetune --labels {folder} --checkpoint {pickled}", "safetensors"),
    ("bench --checkpoints {missing}", "no resunet/unet/encdec"),
]


@pytest.mark.parametrize(("line", "words"), CASES, ids=[c[0] for c in CASES])
def test_a_bad_path_is_one_error_line(
    line: str, words: str, paths: dict[str, Path], capsys
) -> None:
    argv = line.format(**{name: str(path) for name, path in paths.items()}).split()
    before = sorted(p.name for p in paths["folder"].rglob("*"))
    with pytest.raises(SystemExit) as caught:
        main(argv)
    captured = capsys.readouterr()
    errors = [line for line in captured.err.splitlines() if line.startswith("error")]
    assert caught.value.code == 2, captured.err
    assert "Traceback" not in captured.err and len(errors) == 1, captured.err
    assert errors[0].startswith("error: ") and words in errors[0], errors[0]
    assert sorted(p.name for p in paths["folder"].rglob("*")) == before  # nothing written


def test_plan_out_naming_a_folder_is_refused_in_one_line(paths: dict[str, Path], capsys) -> None:
    from tests.conftest import REPO_ROOT, RESUNET_CHECKPOINT

    mug = REPO_ROOT / "sample_objects" / "mug-0000.obj"
    if not (RESUNET_CHECKPOINT.is_file() and mug.is_file()):
        pytest.skip("no trained checkpoint or sample objects")
    with pytest.raises(SystemExit) as caught:
        main(["plan", str(mug), "--n-points", "8000", "--out", str(paths["folder"])])
    errors = capsys.readouterr().err.strip().splitlines()
    assert caught.value.code == 2
    assert len(errors) == 1 and "is a folder; give a file name" in errors[0]


class _FakeStudio:
    """Stands in for the server: records its settings, serves nothing."""

    url = "http://fake"

    def __init__(self, config: object) -> None:
        self.config = config

    def stop(self) -> None:
        pass


@pytest.mark.parametrize(
    ("host", "warned"),
    [
        ("127.0.0.1", False),
        ("localhost", False),
        ("::1", False),
        ("0.0.0.0", True),
        ("192.168.1.20", True),
        ("example.org", True),
    ],
)
def test_app_warns_when_not_on_loopback(
    host: str, warned: bool, paths: dict[str, Path], monkeypatch, capsys
) -> None:
    import time

    from grasp_studio.studio import server

    monkeypatch.setattr(server, "Studio", _FakeStudio)

    def interrupt(_seconds: float) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(time, "sleep", interrupt)
    import socket

    real_lookup = socket.getaddrinfo  # example.org resolves without a network too
    monkeypatch.setattr(
        socket,
        "getaddrinfo",
        lambda name, *a: [] if name == "example.org" else real_lookup(name, *a),
    )
    main(["app", "--objects", str(paths["folder"]), "--host", host])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning")]
    if warned:
        assert len(errors) == 1 and "no authentication" in errors[0] and host in errors[0]
    else:
        assert errors == []


def test_pickles_are_never_loaded(paths: dict[str, Path], monkeypatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a pickle was loaded")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    with pytest.raises(SystemExit):
        main(["app", "--objects", str(paths["folder"]), "--checkpoint", str(paths["pickled"])])
