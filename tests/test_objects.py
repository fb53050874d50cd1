"""Object loading (every format, y-up, the size rule), bad input, label files and export."""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh

from grasp_studio.dataset import load_dataset
from grasp_studio.errors import GraspStudioError
from grasp_studio.objects import (
    DEFAULT_SIZES,
    GraspObject,
    ObjectLoadError,
    check_name,
    default_label_path,
    export_dataset_layout,
    generate_object,
    list_object_files,
    load_labels,
    load_object,
    load_point_cloud,
    object_grids,
    physical_size,
    save_labels,
    save_object,
)
from grasp_studio.objects.loading import cluster_decimate, y_up_to_z_up


def _box_mesh(extents=(0.04, 0.06, 0.10)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents)


def _assert_resting(vertices: np.ndarray, size: float) -> None:
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    assert low[2] == pytest.approx(0.0, abs=1e-9)
    assert (low[:2] + high[:2]) == pytest.approx([0.0, 0.0], abs=1e-9)
    assert float((high - low).max()) == pytest.approx(size, rel=1e-6)


@pytest.mark.parametrize("file_type", ["obj", "off", "ply", "stl", "glb"])
def test_each_mesh_format_loads_in_resting_frame(tmp_path: Path, file_type: str) -> None:
    mesh = _box_mesh()
    mesh.apply_translation([1.0, 2.0, 3.0])
    path = tmp_path / f"thing.{file_type}"
    mesh.export(path)
    obj = load_object(path, up="z")
    assert obj.mesh is not None and obj.points is None
    assert len(obj.mesh.faces) == 12
    # 10 cm is a plausible hand-held size: an unknown file keeps its own size.
    _assert_resting(obj.mesh.vertices, 0.10)
    assert obj.category is None and obj.source == str(path)
    # The tallest side stays vertical (no rotation for z-up files).
    assert obj.mesh.extents[2] == pytest.approx(0.10)


def test_gltf_scene_with_two_parts_is_merged(tmp_path: Path) -> None:
    scene = trimesh.Scene()
    scene.add_geometry(_box_mesh((0.02, 0.02, 0.02)), node_name="a")
    other = _box_mesh((0.02, 0.02, 0.02))
    other.apply_translation([0.1, 0.0, 0.0])
    scene.add_geometry(other, node_name="b")
    path = tmp_path / "pair.gltf"
    scene.export(path)
    obj = load_object(path, up="z")
    assert len(obj.mesh.faces) == 24
    assert obj.size == pytest.approx(0.12)


def test_shapenet_y_up_becomes_z_up(tmp_path: Path) -> None:
    # A y-up "model": tallest along y, like a ShapeNet mug standing up.
    mesh = _box_mesh((0.3, 0.9, 0.2))
    folder = tmp_path / "03797390" / "1a2b3c" / "models"
    folder.mkdir(parents=True)
    path = folder / "model_normalized.obj"
    mesh.export(path)
    auto = load_object(path)  # up="auto": ShapeNet name and synset folder
    assert auto.category == "mug"  # from the synset id
    assert auto.size == DEFAULT_SIZES["mug"]
    assert auto.name == "1a2b3c"
    assert int(np.argmax(auto.mesh.extents)) == 2  # y became z
    forced = load_object(path, up="z")
    assert int(np.argmax(forced.mesh.extents)) == 1
    plain = tmp_path / "tall.obj"
    mesh.export(plain)
    assert int(np.argmax(load_object(plain).mesh.extents)) == 1  # auto keeps z for other files
    assert int(np.argmax(load_object(plain, up="y").mesh.extents)) == 2


def test_y_up_rotation_is_right_handed() -> None:
    rotated = y_up_to_z_up(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))
    assert rotated == pytest.approx(np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0]], dtype=float))


def test_size_rule() -> None:
    assert physical_size("mug", 5.0) == DEFAULT_SIZES["mug"]
    assert physical_size("mug", 5.0, override=0.2) == 0.2
    assert physical_size(None, 0.15) == 0.15  # plausible metres: kept
    assert physical_size(None, 1.0) == 0.20  # a unit-normalized file: default size
    assert physical_size(None, 150.0) == 0.20  # millimetres: default size
    assert physical_size(None, 0.001) == 0.20
    with pytest.raises(ObjectLoadError, match="positive"):
        physical_size(None, 0.1, override=-1.0)


def test_category_from_file_name_sets_size(tmp_path: Path) -> None:
    path = tmp_path / "my_knife_02.stl"
    _box_mesh((1.0, 5.0, 0.2)).export(path)
    obj = load_object(path)
    assert obj.category == "knife" and obj.size == DEFAULT_SIZES["knife"]
    assert load_object(path, category="guitar").size == DEFAULT_SIZES["guitar"]
    assert load_object(path, size=0.3).size == 0.3


def _cloud(n: int = 200, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform([-0.05, -0.03, 0.2], [0.05, 0.03, 0.3], (n, 3))


def _write_pcd(path: Path, points: np.ndarray, mode: str) -> None:
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\n"
        f"TYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {len(points)}\nDATA {mode}\n"
    )
    if mode == "ascii":
        body = "".join(f"{x} {y} {z} 4278190080\n" for x, y, z in points).encode()
    else:
        records = np.zeros(len(points), dtype=[("xyz", "<f4", (3,)), ("rgb", "<u4")])
        records["xyz"] = points
        body = records.tobytes()
    path.write_bytes(header.encode() + body)


@pytest.mark.parametrize("kind", ["pcd-ascii", "pcd-binary", "xyz", "txt", "npy", "ply"])
def test_each_point_cloud_format_loads(tmp_path: Path, kind: str) -> None:
    points = _cloud()
    if kind.startswith("pcd"):
        path = tmp_path / "scan.pcd"
        _write_pcd(path, points, kind.split("-")[1])
    elif kind == "xyz":
        path = tmp_path / "scan.xyz"
        np.savetxt(path, points)
    elif kind == "txt":
        path = tmp_path / "scan.txt"
        np.savetxt(
            path,
            np.hstack([points, np.ones((len(points), 3))]),
            delimiter=",",
            header="x,y,z,r,g,b",
        )
    elif kind == "npy":
        path = tmp_path / "scan.npy"
        np.save(path, points)
    else:
        path = tmp_path / "scan.ply"
        trimesh.PointCloud(points).export(path)
    loaded = load_point_cloud(path)
    assert loaded == pytest.approx(points, abs=1e-6)  # float32 files round to 1e-7
    obj = load_object(path)
    assert obj.mesh is None and obj.points.shape == (200, 3)
    _assert_resting(obj.points, float(np.ptp(points, axis=0).max()))
    sampled, labels = obj.sample_points(50, seed=1)
    assert sampled.shape == (50, 3) and labels is None
    assert obj.sample_points(50, seed=1)[0] == pytest.approx(sampled)


def test_pcd_compressed_is_refused_by_name(tmp_path: Path) -> None:
    path = tmp_path / "scan.pcd"
    _write_pcd(path, _cloud(), "ascii")
    path.write_bytes(path.read_bytes().replace(b"DATA ascii", b"DATA binary_compressed"))
    with pytest.raises(ObjectLoadError, match="binary_compressed is not supported"):
        load_point_cloud(path)


def _big_ply_header(path: Path, faces: int) -> None:
    path.write_text(
        "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
        f"property float y\nproperty float z\nelement face {faces}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("empty.obj", b"", "file is empty"),
        ("noise.ply", os.urandom(2000), "cannot be read as a mesh"),
        ("noise.glb", os.urandom(2000), "cannot be read as a mesh"),
        (
            "noise.stl",
            b"\x00" * 80 + struct.pack("<I", 10**9) + os.urandom(500),
            "not a valid binary STL",
        ),
        ("noise.pcd", b"\x00garbage\xff" * 50, "PCD header has no DATA line"),
        ("noise.npy", os.urandom(500), "cannot be read as a .npy array"),
        ("noise.xyz", os.urandom(500), "not a text point list"),
        ("vertices_only.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "the mesh has no faces"),
        ("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or inf"),
        ("point.obj", b"v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n", "all points coincide"),
        ("thing.dwg", b"something", "unknown format"),
    ],
)
def test_bad_input_gives_one_line_error(
    tmp_path: Path, name: str, content: bytes, message: str
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ObjectLoadError, match=message) as error:
        load_object(path)
    assert isinstance(error.value, GraspStudioError)
    assert "\n" not in str(error.value) and name in str(error.value)


def test_missing_file_and_wrong_npy_shape(tmp_path: Path) -> None:
    with pytest.raises(ObjectLoadError, match="no such file"):
        load_object(tmp_path / "absent.obj")
    np.save(tmp_path / "wide.npy", np.zeros((10, 4)))
    with pytest.raises(ObjectLoadError, match=r"expected \(N, 3\)"):
        load_point_cloud(tmp_path / "wide.npy")


def test_five_million_faces_refused_before_parsing(tmp_path: Path) -> None:
    path = tmp_path / "huge.ply"
    _big_ply_header(path, 5_000_000)
    with pytest.raises(ObjectLoadError, match="5,000,000 faces is above the 2,000,000-face limit"):
        load_object(path)
    obj_path = tmp_path / "huge.obj"
    obj_path.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n" + b"f 1 2 3\n" * 2_000_001)
    with pytest.raises(ObjectLoadError, match="2,000,001 faces is above"):
        load_object(obj_path)


def test_large_mesh_is_decimated_by_clustering() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5)  # 20480 faces
    small = cluster_decimate(sphere, 2000)
    assert 500 < len(small.faces) <= 2400
    assert small.volume == pytest.approx(sphere.volume, rel=0.05)


def test_open_and_self_intersecting_meshes_load(tmp_path: Path) -> None:
    box = _box_mesh()
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])
    open_box.export(tmp_path / "open.obj")
    assert not load_object(tmp_path / "open.obj").mesh.is_watertight
    crossing = trimesh.util.concatenate(
        [
            _box_mesh(),
            _box_mesh().apply_transform(trimesh.transformations.rotation_matrix(0.7, [1, 0, 0])),
        ]
    )
    crossing.export(tmp_path / "crossing.stl")
    assert len(load_object(tmp_path / "crossing.stl").mesh.faces) == 24


def test_unsafe_names_are_refused(tmp_path: Path) -> None:
    # "mug\n": a regex anchored with "$" would accept the trailing newline.
    for name in ("../evil", "a/b", "..", ".hidden", "", "x\\y", "mug\n", "mug\nx", "\nmug"):
        with pytest.raises(ObjectLoadError, match="not allowed"):
            check_name(name)
    assert check_name("mug-0003.v2") == "mug-0003.v2"
    points, labels = _cloud(), np.zeros(200, bool)
    with pytest.raises(ObjectLoadError, match="not allowed"):
        export_dataset_layout([(points, labels)], tmp_path, category="../mug")
    obj = generate_object("mug", 0)
    obj.name = "../../escape"
    with pytest.raises(ObjectLoadError, match="not allowed"):
        save_object(obj, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_labels_round_trip_losslessly(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    points = rng.normal(size=(500, 3))
    labels = rng.random(500) < 0.3
    face_labels = rng.random(77) < 0.5
    metadata = {"category": "mug", "size": 0.11, "author": "studio", "nested": {"a": [1, 2]}}
    path = save_labels(
        tmp_path / "mug.labels.npz", points, labels, face_labels=face_labels, metadata=metadata
    )
    loaded = load_labels(path)
    assert np.array_equal(loaded.points, points) and loaded.points.dtype == np.float64
    assert np.array_equal(loaded.labels, labels) and loaded.labels.dtype == bool
    assert np.array_equal(loaded.face_labels, face_labels)
    assert loaded.metadata == metadata
    no_faces = load_labels(save_labels(tmp_path / "b.labels.npz", points, labels))
    assert no_faces.face_labels is None and no_faces.metadata == {}
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())  # atomic: no leftovers


def test_bad_label_input(tmp_path: Path) -> None:
    points = _cloud()
    with pytest.raises(ObjectLoadError, match=r"shape \(200,\)"):
        save_labels(tmp_path / "x.labels.npz", points, np.zeros(10, bool))
    with pytest.raises(ObjectLoadError, match="boolean"):
        save_labels(tmp_path / "x.labels.npz", points, np.full(200, 0.5))
    with pytest.raises(GraspStudioError, match="NaN"):
        save_labels(tmp_path / "x.labels.npz", np.full((200, 3), np.nan), np.zeros(200, bool))
    with pytest.raises(ObjectLoadError, match="JSON"):
        save_labels(
            tmp_path / "x.labels.npz", points, np.zeros(200, bool), metadata={"a": object()}
        )
    (tmp_path / "junk.labels.npz").write_bytes(b"junk")
    with pytest.raises(ObjectLoadError, match="not a label file"):
        load_labels(tmp_path / "junk.labels.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ObjectLoadError, match="missing labels, metadata, points"):
        load_labels(tmp_path / "other.npz")


def test_saved_object_reloads_with_its_labels(tmp_path: Path) -> None:
    obj = generate_object("mug", 4)
    mesh_path, label_path = save_object(obj, tmp_path)
    assert label_path == default_label_path(mesh_path)
    assert json.loads(json.dumps(load_labels(label_path).metadata))["graspable_parts"] == ["handle"]
    loaded = load_object(mesh_path)
    assert loaded.category == "mug" and loaded.size == pytest.approx(obj.size)
    assert np.array_equal(loaded.face_labels, obj.face_labels)
    assert loaded.mesh.vertices == pytest.approx(obj.mesh.vertices, abs=1e-6)
    assert list_object_files(tmp_path) == [label_path, mesh_path]
    assert load_object(mesh_path, labels=None).face_labels is None


def test_point_labels_transfer_to_faces_when_face_count_differs(tmp_path: Path) -> None:
    obj = generate_object("knife", 1)
    mesh_path, _ = save_object(obj, tmp_path)
    points, labels = obj.sample_points(4000, seed=2)
    # Only point labels (as a point-labelling tool writes them): faces get the nearest label.
    save_labels(default_label_path(mesh_path), points, labels, metadata={"size": obj.size})
    loaded = load_object(mesh_path)
    agreement = (loaded.face_labels == obj.face_labels).mean()
    assert agreement > 0.9


def test_point_cloud_labels_attach(tmp_path: Path) -> None:
    points = _cloud()
    np.save(tmp_path / "scan.npy", points)
    labels = points[:, 0] > 0
    obj = load_object(tmp_path / "scan.npy")
    save_labels(tmp_path / "scan.labels.npz", obj.points, labels)
    again = load_object(tmp_path / "scan.npy")
    assert np.array_equal(again.point_labels, labels)
    assert np.array_equal(again.sample_points()[1], labels)


def test_export_reads_back_as_the_dataset_layout(tmp_path: Path) -> None:
    objects = [generate_object("mug", seed) for seed in range(3)]
    models, labels = export_dataset_layout(objects, tmp_path / "ds", category="mug")
    assert models.name == "mug_point_cloud_models.npy"
    assert labels.name == "mug_point_cloud_grasp_affordance.npy"
    raw = np.load(models)
    assert raw.shape == (3, 32, 32, 32) and raw.dtype == np.float64
    dataset = load_dataset(tmp_path / "ds")
    assert dataset.categories == ("mug",) * 3
    for index, obj in enumerate(objects):
        occupancy, graspable = object_grids(obj)
        assert np.array_equal(dataset.occupancy[index], occupancy)
        assert np.array_equal(dataset.graspable[index], graspable)
        assert 0 < graspable.sum() < occupancy.sum()


def test_export_refuses_unlabelled(tmp_path: Path) -> None:
    unlabelled = GraspObject("x", None, None, _cloud(), None, None, 0.1, "test")
    with pytest.raises(ObjectLoadError, match="no graspable labels"):
        export_dataset_layout([unlabelled], tmp_path, category="mug")
    with pytest.raises(ObjectLoadError, match="nothing to export"):
        export_dataset_layout([], tmp_path, category="mug")


def test_list_object_files(tmp_path: Path) -> None:
    for name in ("b.obj", "a.pcd", "c.labels.npz", "notes.md", ".hidden.obj"):
        (tmp_path / name).write_text("x")
    (tmp_path / "sub").mkdir()
    assert [p.name for p in list_object_files(tmp_path)] == ["a.pcd", "b.obj", "c.labels.npz"]
    with pytest.raises(ObjectLoadError, match="not a folder"):
        list_object_files(tmp_path / "b.obj")


def test_objects_command_generate_info_export(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from grasp_studio.cli import main

    out = tmp_path / "objects"
    main(["objects", "generate", "--out", str(out), "--per-category", "2", "--seed", "5",
          "--categories", "mug", "pan", "--readme"])  # fmt: skip
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [f"{c}-000{s}.{e}" for c in ("mug", "pan") for s in (5, 6) for e in ("obj", "labels.npz")]
        + ["README.md"]
    )
    assert "| pan-0006 | pan | no | 0.36 |" in (out / "README.md").read_text()
    capsys.readouterr()
    main(["objects", "info", str(out), "--json"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["name"] for r in rows] == ["mug-0005", "mug-0006", "pan-0005", "pan-0006"]
    assert all(0 < r["graspable_fraction"] < 0.3 for r in rows)
    main(["objects", "export", "--inputs", str(out / "mug-0005.obj"), str(out / "mug-0006.obj"),
          "--out", str(tmp_path / "ds"), "--category", "mug"])  # fmt: skip
    assert len(load_dataset(tmp_path / "ds")) == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["objects", "info", str(tmp_path / "absent.obj")])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.strip().count("\n") == 0
