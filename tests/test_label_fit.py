"""Label files say what they belong to: another object's labels are refused in one line naming
both, and every metadata field a reader uses is checked (no traceback)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.cli import main
from grasp_studio.objects import (
    ObjectLoadError,
    generate_object,
    load_labels,
    load_object,
    save_labels,
    save_object,
)
from grasp_studio.objects.labels import geometry_fingerprint
from grasp_studio.studio.session import StudioSession


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A generated mug and chair saved as mesh + label files, once."""
    folder = tmp_path_factory.mktemp("objects")
    for category in ("mug", "chair"):
        save_object(generate_object(category, 0), folder / category)
    return folder


@pytest.fixture
def saved(pristine: Path, tmp_path: Path) -> dict[str, Path]:
    """This test's own copy of the mug and the chair: mesh paths by category."""
    shutil.copytree(pristine, tmp_path / "objects")
    return {c: tmp_path / "objects" / c / f"{c}-0000.obj" for c in ("mug", "chair")}


def test_saved_labels_carry_the_geometry_they_belong_to(saved: dict[str, Path]) -> None:
    mug = load_object(saved["mug"])
    metadata = load_labels(saved["mug"].with_name("mug-0000.labels.npz")).metadata
    assert metadata["geometry"] == geometry_fingerprint(mug)
    assert metadata["geometry"]["n_faces"] == len(mug.mesh.faces)
    assert mug.face_labels is not None and mug.face_labels.any()


def test_another_objects_labels_are_refused_naming_both(saved: dict[str, Path]) -> None:
    mug_labels = saved["mug"].with_name("mug-0000.labels.npz")
    shutil.copy(saved["chair"].with_name("chair-0000.labels.npz"), mug_labels)
    with pytest.raises(
        ObjectLoadError,
        match=r"labels of chair-0000 \(.* faces.*\) do not fit "
        r"mug-0000 \(.* faces",
    ):
        load_object(saved["mug"])


def _old_style(path: Path, **changes: object) -> Path:
    """Rewrite a label file as files without a fingerprint were, with metadata changes."""
    label_file = load_labels(path)
    metadata = {k: v for k, v in label_file.metadata.items() if k != "geometry"}
    metadata.update(changes)
    return save_labels(
        path,
        label_file.points,
        label_file.labels,
        face_labels=label_file.face_labels,
        metadata=metadata,
    )


def test_old_label_files_of_another_object_are_refused_too(
    saved: dict[str, Path], tmp_path: Path
) -> None:
    mug_labels = saved["mug"].with_name("mug-0000.labels.npz")
    own = Path(shutil.copy(mug_labels, tmp_path / "own.labels.npz"))
    shutil.copy(saved["chair"].with_name("chair-0000.labels.npz"), mug_labels)
    _old_style(mug_labels)  # face labels of the chair's face count
    with pytest.raises(ObjectLoadError, match=r"labels of chair-0000 \(108 faces\) do not fit"):
        load_object(saved["mug"])
    chair = load_labels(mug_labels)
    save_labels(mug_labels, chair.points, chair.labels, metadata=chair.metadata)  # points only
    with pytest.raises(ObjectLoadError, match=r"\(a chair\) do not fit mug-0000 \(a mug\)"):
        load_object(saved["mug"])
    # An old file of the object itself still loads.
    _old_style(Path(shutil.copy(own, mug_labels)))
    assert load_object(saved["mug"]).face_labels is not None


@pytest.mark.parametrize(
    ("size", "shown"),
    [
        (0, "0"),
        ("abc", "'abc'"),
        ("nan", "'nan'"),
        (None, "None"),
        (float("nan"), "nan"),
        (-1.0, "-1.0"),
        (True, "True"),
    ],
)
def test_every_bad_size_is_one_line(
    saved: dict[str, Path], size: object, shown: str, capsys
) -> None:
    label_path = saved["mug"].with_name("mug-0000.labels.npz")
    label_file = load_labels(label_path)
    # Points only (no face labels): the size is what carries the points to the mesh.
    save_labels(
        label_path,
        label_file.points,
        label_file.labels,
        metadata={**label_file.metadata, "size": size},
    )
    with pytest.raises(
        ObjectLoadError,
        match=rf"metadata size must be a positive number of "
        rf"metres, got {shown}",
    ):
        load_labels(label_path)
    with pytest.raises(SystemExit) as caught:
        main(["objects", "info", str(saved["mug"])])
    assert caught.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("error: ") and "metadata size" in error[0]


@pytest.mark.parametrize(
    "change",
    [
        {"category": 3},
        {"name": ["mug"]},
        {"graspable_parts": "handle"},
        {"geometry": "mug"},
        {"geometry": {"n_faces": "1088"}},
        {"geometry": {"n_faces": 1088, "faces_sha256": 5}},
    ],
)
def test_other_metadata_fields_are_checked(saved: dict[str, Path], change: dict) -> None:
    label_path = saved["mug"].with_name("mug-0000.labels.npz")
    label_file = load_labels(label_path)
    save_labels(
        label_path, label_file.points, label_file.labels, metadata={**label_file.metadata, **change}
    )
    with pytest.raises(ObjectLoadError, match=f"metadata {next(iter(change))}"):
        load_labels(label_path)


def test_metadata_that_is_not_an_object_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.labels.npz"
    np.savez(path, points=np.zeros((3, 3)), labels=np.zeros(3, bool), metadata=json.dumps([1]))
    with pytest.raises(ObjectLoadError, match="metadata must be a JSON object"):
        load_labels(path)


def test_the_studio_writes_the_fingerprint_and_refuses_another_objects_labels(
    tmp_path: Path, saved: dict[str, Path]
) -> None:
    session = StudioSession(labels_dir=tmp_path / "labels", point_count=3000)
    session.set_object(load_object(saved["mug"]), saved["mug"])
    path, _ = session.save_labels()
    assert load_labels(path).metadata["geometry"] == geometry_fingerprint(session.object)
    session.load_labels(path)  # its own labels load back
    with pytest.raises(ObjectLoadError, match=r"labels of chair-0000 .* do not fit mug-0000"):
        session.load_labels(saved["chair"].with_name("chair-0000.labels.npz"))


def test_one_fit_check_refuses_a_sibling_by_position(tmp_path: Path) -> None:
    """mug-0001's labels, without a fingerprint, have mug-0000's face count and category: only
    where the points lie tells them apart, for loading an object and for a label set alike."""
    from grasp_studio.label_sets import LabelSetError, load_label_set

    for name in ("mug-0000", "mug-0001"):
        save_object(generate_object("mug", int(name[-1])), tmp_path / name)
    target = tmp_path / "mug-0000" / "mug-0000.obj"
    labels = target.with_name("mug-0000.labels.npz")
    shutil.copy(tmp_path / "mug-0001" / "mug-0001.labels.npz", labels)
    _old_style(labels)
    with pytest.raises(ObjectLoadError, match=r"labels of mug-0001 do not lie on mug-0000"):
        load_object(target)
    with pytest.raises(LabelSetError, match=r"labels of mug-0001 do not lie on mug-0000"):
        load_label_set(labels, target)
    # The object's own labels, without a fingerprint, lie on it.
    save_object(generate_object("mug", 0), tmp_path / "own")
    own = _old_style(tmp_path / "own" / "mug-0000.labels.npz")
    assert load_object(own.with_name("mug-0000.obj")).face_labels is not None
    assert load_label_set(own, own.with_name("mug-0000.obj")).labels.any()
