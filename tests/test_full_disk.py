"""A full disk: each writer fails with one ``error:`` line naming its file, and leaves nothing
half-written (a generated object is written with its labels or not at all)."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from grasp_studio.cli import main
from tests.conftest import REPO_ROOT, RESUNET_CHECKPOINT


@pytest.fixture
def disk_full(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every flush to disk fails as on a full disk (data is flushed before it is renamed)."""

    def no_space(descriptor: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("grasp_studio.safe_files.os.fsync", no_space)


def _fails_naming(argv: list[str], name: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        main(argv)
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error")]
    assert caught.value.code == 2 and "Traceback" not in err and len(errors) == 1, err
    assert name in errors[0] and "No space left on device" in errors[0], errors[0]


def test_a_full_disk_is_one_line_naming_the_file_and_nothing_half_written(
    tmp_path: Path, disk_full: None, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    objects = tmp_path / "objects"
    _fails_naming(
        [
            "objects",
            "generate",
            "--out",
            str(objects),
            "--categories",
            "mug",
            "--per-category",
            "1",
        ],
        "mug-0000",
        capsys,
    )
    assert not objects.exists() or list(objects.iterdir()) == []  # neither mesh nor labels

    mug = REPO_ROOT / "sample_objects" / "mug-0000.obj"
    if RESUNET_CHECKPOINT.is_file() and mug.is_file():
        plan = tmp_path / "plan.npz"
        _fails_naming(
            ["plan", str(mug), "--n-points", "4000", "--out", str(plan)], "plan.npz", capsys
        )
        assert not plan.exists()

    monkeypatch.undo()  # space again: labelled objects to export
    main(
        ["objects", "generate", "--out", str(objects), "--categories", "mug", "--per-category", "1"]
    )
    assert sorted(p.name for p in objects.iterdir()) == ["mug-0000.labels.npz", "mug-0000.obj"]
    capsys.readouterr()
    monkeypatch.setattr(
        "grasp_studio.safe_files.os.fsync",
        lambda _: (_ for _ in ()).throw(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))),
    )
    export = tmp_path / "export"
    _fails_naming(
        ["objects", "export", "--inputs", str(objects), "--category", "mug", "--out", str(export)],
        "export",
        capsys,
    )
    assert not export.exists() or not [p for p in export.rglob("*") if p.is_file()]
