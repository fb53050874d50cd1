"""Bounded inputs: options out of range, hostile checkpoint headers and hostile mesh / cloud
files are each refused in one line, before anything large is allocated."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from grasp_studio.checkpoints import (
    CheckpointError,
    CheckpointInfo,
    load_checkpoint,
    save_checkpoint,
)
from grasp_studio.cli import main
from grasp_studio.dataset import LABELS_SUFFIX, MODELS_SUFFIX
from grasp_studio.networks import build_network
from grasp_studio.objects import ObjectLoadError, load_object
from tests.conftest import REPO_ROOT

MUG = REPO_ROOT / "sample_objects" / "mug-0000.obj"

OPTION_CASES = [
    ("plan {mug} --seed -1", "--seed must be between 0 and 4294967295, got -1"),
    ("plan {mug} --seed 12345678901234567890123", "--seed must be between"),
    ("plan {mug} --n-points 100000000", "--n-points must be between 1 and 2000000"),
    ("finetune --labels {tmp} --threads 100000", "--threads must be between 0 and"),
    ("bench --threads 100000", "--threads must be between 0 and"),
    ("objects generate --out {tmp}/g --seed -3", "--seed must be between"),
    ("app --port 70000", "--port must be between 0 and 65535"),
    ("app --host no.such.host.invalid", "--host no.such.host.invalid: not a known host"),
    ("eval --data {empty} --split all", "no models to evaluate"),
]
if not torch.cuda.is_available():
    OPTION_CASES.append(("plan {mug} --device cuda", "--device cuda: "))


@pytest.mark.parametrize(("line", "words"), OPTION_CASES, ids=[c[0] for c in OPTION_CASES])
def test_an_option_out_of_range_is_one_error_line(
    line: str, words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    for suffix in (MODELS_SUFFIX, LABELS_SUFFIX):
        np.save(empty / f"mug{suffix}", np.zeros((0, 32, 32, 32), dtype=bool))
    argv = line.format(mug=MUG, tmp=tmp_path, empty=empty).split()
    with pytest.raises(SystemExit) as caught:
        main(argv)
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error")]
    assert caught.value.code == 2 and "Traceback" not in err and len(errors) == 1, err
    assert words in errors[0], errors[0]
    assert not (tmp_path / "g").exists()


def _rewrite(path: Path, good: Path, header: bytes | None = None, **metadata: object) -> Path:
    raw = good.read_bytes()
    length = struct.unpack("<Q", raw[:8])[0]
    if header is None:
        parsed = json.loads(raw[8 : 8 + length])
        info = json.loads(parsed["__metadata__"]["grasp_studio"])
        parsed["__metadata__"]["grasp_studio"] = json.dumps({**info, **metadata})
        header = json.dumps(parsed).encode()
    path.write_bytes(struct.pack("<Q", len(header)) + header + raw[8 + length :])
    return path


def test_hostile_checkpoint_headers_are_refused_before_allocating(tmp_path: Path) -> None:
    model = build_network("unet", base_width=4, levels=2)
    good = save_checkpoint(tmp_path / "good.safetensors", model, CheckpointInfo("unet", 4, 2))
    raw = good.read_bytes()
    text = raw[8 : 8 + struct.unpack("<Q", raw[:8])[0]].decode()
    first = json.loads(text)
    name = next(k for k in first if k != "__metadata__")
    end = first[name]["data_offsets"][1]
    infinite = text.replace(f'"data_offsets":[0,{end}]', '"data_offsets":[0,Infinity]', 1)
    assert infinite != text
    cases = {
        "Infinity is not a JSON number": _rewrite(tmp_path / "inf.st", good, infinite.encode()),
        "nested deeper than 64": _rewrite(
            tmp_path / "deep.st", good, b"[" * 200_000 + b"]" * 200_000
        ),
        "damaged grasp_studio metadata (nested": _rewrite(
            tmp_path / "deep-meta.st",
            good,
            json.dumps({**first, "__metadata__": {"grasp_studio": "[" * 100_000}}).encode(),
        ),
        # Weights of width 4 under a header that says 100 000: refused from the shapes alone
        # (the network it names would take terabytes).
        "of width 100000 and 2 levels (encoder": _rewrite(
            tmp_path / "wide.st", good, base_width=100_000
        ),
    }
    for words, path in cases.items():
        with pytest.raises(CheckpointError, match="^" + str(path)) as info:
            load_checkpoint(path)
        assert words in str(info.value), info.value
    assert load_checkpoint(good)[1].base_width == 4


def test_hostile_mesh_and_cloud_files_are_refused_naming_the_problem(tmp_path: Path) -> None:
    ply = tmp_path / "faces.ply"
    header = "ply\nformat ascii 1.0\nelement vertex 3\n" + "".join(
        f"property float {a}\n" for a in "xyz"
    )
    ply.write_text(
        header + "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 7\n"
    )
    pcd = "FIELDS x y z\nSIZE 4 4 4\nTYPE {}\nCOUNT {}\nPOINTS 3\nDATA ascii\n"
    rows = "0 0 0\n1 0 0\n0 1 1\n"
    (tmp_path / "type.pcd").write_text(pcd.format("F F Q", "1 1 1") + rows)
    (tmp_path / "count.pcd").write_text(pcd.format("F F F", "1 1 0") + rows)
    (tmp_path / "short.pcd").write_text(pcd.format("F F F", "1 1 1") + "0 0\n1 0\n0 1\n")
    part = trimesh.creation.icosphere(subdivisions=3)  # 1 280 faces, placed 1 600 times
    scene = trimesh.Scene()
    for i in range(1600):
        scene.add_geometry(
            part,
            geom_name="part",
            node_name=f"n{i}",
            transform=trimesh.transformations.translation_matrix([3.0 * i, 0, 0]),
        )
    (tmp_path / "nodes.glb").write_bytes(scene.export(file_type="glb"))
    cases = {
        "faces.ply": "1 face(s) use vertices the file does not have (it has 3)",
        "type.pcd": "PCD field z has TYPE Q",
        "count.pcd": "PCD field z has COUNT 0",
        "short.pcd": "PCD rows have 2 values, its fields declare 3",
        "nodes.glb": "2,048,000 faces (all instances) is above the 2,000,000-face limit",
    }
    for name, words in cases.items():
        with pytest.raises(ObjectLoadError) as info:
            load_object(tmp_path / name)
        assert str(info.value).startswith(str(tmp_path / name)) and words in str(info.value)
