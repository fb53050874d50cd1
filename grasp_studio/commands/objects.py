"""``grasp-studio objects``: write generated objects, export labelled objects, inspect files."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from grasp_studio.errors import GraspStudioError

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject


@dataclasses.dataclass(frozen=True)
class Generate:
    """Write labelled parametric objects (mesh + .labels.npz each) for trials or sample sets."""

    out: Path
    """Folder to write into (created if needed)."""
    per_category: int = 3
    """Objects per category, seeds SEED .. SEED+K-1."""
    seed: int = 0
    """First seed."""
    categories: tuple[str, ...] = ()
    """Categories (default: the five known and all never-seen ones)."""
    novel_per_category: int = -1
    """Objects per never-seen category (-1: same as --per-category)."""
    file_type: Literal["obj", "ply"] = "obj"
    """Mesh file format."""
    readme: bool = False
    """Also write OUT/README.md with a table of what is there."""


@dataclasses.dataclass(frozen=True)
class Export:
    """Export labelled objects (object files with their label files) to the dataset layout."""

    inputs: tuple[Path, ...]
    """Object files or folders of them; each needs its .labels.npz."""
    out: Path
    """Folder for {category}_point_cloud_models.npy and _grasp_affordance.npy."""
    category: str
    """Category name for the file names."""
    seed: int = 0
    """Surface sampling seed."""


@dataclasses.dataclass(frozen=True)
class Info:
    """Load object files and print what they are (name, category, size, faces, labels)."""

    paths: tyro.conf.Positional[tuple[Path, ...]]
    """Object files or folders."""
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False
    """Print one JSON object per line instead of a table."""


def _object_files(paths: tuple[Path, ...]) -> list[Path]:
    from grasp_studio.objects import LABEL_SUFFIX, list_object_files

    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            files += [p for p in list_object_files(path) if not p.name.endswith(LABEL_SUFFIX)]
        else:
            files.append(path)
    if not files:
        raise GraspStudioError(f"no object files in {' '.join(map(str, paths))}")
    return files


def _describe(obj: GraspObject) -> dict[str, object]:
    labels = obj.face_labels if obj.face_labels is not None else obj.point_labels
    fraction = None
    if obj.mesh is not None and obj.face_labels is not None:
        fraction = float(obj.mesh.area_faces[obj.face_labels].sum() / obj.mesh.area)
    elif labels is not None:
        fraction = float(labels.mean())
    return {
        "name": obj.name,
        "category": obj.category,
        "size": round(obj.size, 4),
        "faces": None if obj.mesh is None else len(obj.mesh.faces),
        "points": None if obj.points is None else len(obj.points),
        "graspable_parts": obj.graspable_parts,
        "graspable_fraction": None if fraction is None else round(fraction, 3),
        "source": obj.source,
    }


def _readme(rows: list[dict[str, object]], files: dict[str, Path]) -> str:
    from grasp_studio.objects import DEFAULT_SIZES, KNOWN_CATEGORIES, default_label_path

    lines = [
        "# Sample objects",
        "",
        "Parametric ShapeNet-style objects made by `grasp_studio.objects.generate_object`, each a",
        "z-up mesh in metres (resting frame: centred in x/y, lowest point at z = 0) plus its",
        "`.labels.npz` (per-face and per-point graspable labels; format in",
        "`grasp_studio/objects/labels.py`).",
        f"Known categories (the networks were trained on them): {', '.join(KNOWN_CATEGORIES)};",
        "the others are never-seen categories labelled by the same rule (where a person holds it).",
        "Sizes are the category defaults of `DEFAULT_SIZES`"
        f" ({', '.join(f'{k} {v:g} m' for k, v in DEFAULT_SIZES.items())}).",
        "",
        'Load one with `grasp_studio.objects.load_object("sample_objects/mug-0000.obj")`: the',
        "label file beside it is picked up. Regenerate the set with:",
        "",
        "```",
        "grasp-studio objects generate --out sample_objects --per-category 3 "
        "--novel-per-category 1 --readme",
        "```",
        "",
        "| name | category | known | size (m) | faces | kB | graspable part | graspable area |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        path = files[str(row["name"])]
        kilobytes = (path.stat().st_size + default_label_path(path).stat().st_size) / 1000
        cells = [
            row["name"],
            row["category"],
            "yes" if row["category"] in KNOWN_CATEGORIES else "no",
            f"{row['size']:.2f}",
            row["faces"],
            f"{kilobytes:.0f}",
            ", ".join(row["graspable_parts"]),  # type: ignore[arg-type]
            f"{100 * row['graspable_fraction']:.0f} %",  # type: ignore[operator]
        ]
        lines.append("| " + " | ".join(str(cell) for cell in cells) + " |")
    return "\n".join(lines) + "\n"


def _generate(command: Generate) -> None:
    from grasp_studio.objects import (
        GENERATED_CATEGORIES,
        KNOWN_CATEGORIES,
        generate_object,
        save_object,
    )
    from grasp_studio.safe_files import atomic_write_bytes

    categories = command.categories or GENERATED_CATEGORIES
    rows, files = [], {}
    for category in categories:
        count = command.per_category
        if category not in KNOWN_CATEGORIES and command.novel_per_category >= 0:
            count = command.novel_per_category
        for seed in range(command.seed, command.seed + count):
            obj = generate_object(category, seed)
            assert obj.mesh is not None  # generated objects are meshes
            mesh_path, _ = save_object(obj, command.out, file_type=command.file_type)
            rows.append(_describe(obj))
            files[obj.name] = mesh_path
            print(f"{mesh_path}  ({len(obj.mesh.faces)} faces, {obj.size:.2f} m)")
    if command.readme:
        atomic_write_bytes(command.out / "README.md", _readme(rows, files).encode())


def _export(command: Export) -> None:
    from grasp_studio.objects import export_dataset_layout, load_object

    objects = [load_object(path) for path in _object_files(command.inputs)]
    unlabelled = [obj.name for obj in objects if not obj.is_labelled]
    if unlabelled:
        raise GraspStudioError(f"no label file for {', '.join(unlabelled[:3])}: label them first")
    models, labels = export_dataset_layout(
        objects, command.out, category=command.category, seed=command.seed
    )
    print(f"{models}\n{labels}\n({len(objects)} models)")


def _info(command: Info) -> None:
    from grasp_studio.objects import load_object

    for path in _object_files(command.paths):
        row = _describe(load_object(path))
        if command.json_output:
            print(json.dumps(row))
        else:
            count = (
                f"{row['faces']} faces" if row["faces"] is not None else f"{row['points']} points"
            )
            labelled = (
                "unlabelled"
                if row["graspable_fraction"] is None
                else f"{row['graspable_fraction']:.0%} graspable"
            )
            category = row["category"] or "-"
            print(f"{row['name']:<24}{category:<12}{row['size']:>6.2f} m  {count:<14}{labelled}")


def objects(
    command: Annotated[
        Annotated[Generate, tyro.conf.subcommand("generate")]
        | Annotated[Export, tyro.conf.subcommand("export")]
        | Annotated[Info, tyro.conf.subcommand("info")],
        tyro.conf.arg(name=""),
    ],
) -> None:
    """Objects: generate labelled sample objects, export labelled objects, inspect files."""
    if isinstance(command, Generate):
        _generate(command)
    elif isinstance(command, Export):
        _export(command)
    else:
        _info(command)
