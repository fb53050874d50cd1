"""Loading what users bring: meshes (OBJ, OFF, PLY, STL, GLB/GLTF) and point clouds (PLY, PCD,
XYZ/TXT, NPY), into the resting frame at a physical size (see :func:`physical_size`).

Every failure is an :class:`ObjectLoadError` with one line naming the file: an empty file,
garbage bytes, a mesh without faces, NaN coordinates, a mesh above :data:`MAX_FACES` faces
(refused before parsing where the header tells the count). Meshes above
:data:`DECIMATE_ABOVE_FACES` are simplified by vertex clustering. Open or self-intersecting
meshes load as they are (sampling and the simulator's convex decomposition cope).
"""

from __future__ import annotations

import re
import struct
import warnings
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from grasp_studio.objects.records import (
    DEFAULT_SIZES,
    LABEL_SUFFIX,
    GraspObject,
    ObjectLoadError,
    default_label_path,
    physical_size,
    resting_offset,
)

MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")
POINT_CLOUD_SUFFIXES = (".pcd", ".xyz", ".txt", ".npy", ".ply")
# Meshes with more faces than this are refused (the limit is named in the message).
MAX_FACES = 2_000_000
# Meshes with more faces than this are simplified to about this many (vertex clustering).
DECIMATE_ABOVE_FACES = 200_000
# Files larger than this are refused before reading.
MAX_FILE_BYTES = 512 * 1024 * 1024
# Scene nodes that place a geometry (GLB/GLTF instances): an object made of parts has tens.
MAX_SCENE_INSTANCES = 10_000
# Points of a point-cloud file (a scanner's frame holds about 300 000).
MAX_CLOUD_POINTS = 20_000_000

# ShapeNetCore synset ids of the paper's categories, to guess a category from a ShapeNet path.
SHAPENET_SYNSETS = {
    "03797390": "mug",
    "03001627": "chair",
    "03624134": "knife",
    "03467517": "guitar",
    "03636649": "lamp",
    "02876657": "bottle",
}


def _check_file(path: Path) -> None:
    if not path.exists():
        raise ObjectLoadError(f"{path}: no such file")
    if not path.is_file():
        raise ObjectLoadError(f"{path}: not a file")
    size = path.stat().st_size
    if size == 0:
        raise ObjectLoadError(f"{path}: file is empty")
    if size > MAX_FILE_BYTES:
        raise ObjectLoadError(
            f"{path}: {size / 2**20:.0f} MiB is above the {MAX_FILE_BYTES / 2**20:.0f} MiB limit"
        )


def looks_like_shapenet(path: Path) -> bool:
    """True for ShapeNetCore files: ``model_normalized.*`` or a path under a synset id folder."""
    if path.name.startswith("model_normalized"):
        return True
    return any(
        part.lower().startswith("shapenet") or part in SHAPENET_SYNSETS for part in path.parts
    )


def guess_category(path: str | Path) -> str | None:
    """Category named by a path: a ShapeNet synset folder, or a word like ``mug`` in the name."""
    path = Path(path)
    for part in path.parts:
        if part in SHAPENET_SYNSETS:
            return SHAPENET_SYNSETS[part]
    words = re.split(r"[^a-z]+", path.stem.lower())
    for word in words:
        if word in DEFAULT_SIZES:
            return word
    return None


def _declared_face_count(path: Path) -> int | None:
    """Face count from the header (PLY, OFF, binary STL) or a fast scan (OBJ), without parsing."""
    suffix = path.suffix.lower()
    with path.open("rb") as file:
        head = file.read(4096)
    if suffix == ".ply":
        match = re.search(rb"element\s+face\s+(\d+)", head)
        return int(match.group(1)) if match else 0
    if suffix == ".off":
        lines = (line.split("#")[0] for line in head.decode("latin-1").splitlines())
        tokens = " ".join(lines).split()
        if tokens and tokens[0].upper().endswith("OFF"):
            tokens = tokens[1:]
        return int(tokens[1]) if len(tokens) >= 2 and tokens[1].isdigit() else None
    if suffix == ".stl" and not head.lstrip().lower().startswith(b"solid") and len(head) >= 84:
        declared = struct.unpack("<I", head[80:84])[0]
        room = (path.stat().st_size - 84) // 50
        if declared != room:
            raise ObjectLoadError(
                f"{path}: not a valid binary STL (declares {declared:,} faces, holds {room:,})"
            )
        return declared
    if suffix == ".obj":
        data = path.read_bytes()
        return data.count(b"\nf ") + int(data.startswith(b"f "))
    return None


def cluster_decimate(mesh: trimesh.Trimesh, target_faces: int) -> trimesh.Trimesh:
    """Simplify a mesh by merging vertices on a grid (vertex clustering), to about ``target_faces``.

    Coarse but dependency-free and linear-time; the result keeps the shape to within one cell
    (it may have non-manifold edges where thin parts collapse).
    """
    extent = float(mesh.extents.max())
    cells = max(8, int(np.sqrt(target_faces / 2.0)))  # surface faces scale with cells²
    for _ in range(8):
        keys = np.floor((mesh.vertices - mesh.bounds[0]) / (extent / cells)).astype(np.int64)
        _, cluster = np.unique(keys, axis=0, return_inverse=True)
        cluster = cluster.reshape(-1)
        faces = cluster[mesh.faces]
        faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])]
        faces = faces[faces[:, 0] != faces[:, 2]]
        # One face per distinct vertex triple (collapsed neighbours often coincide).
        _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
        faces = faces[np.sort(first)]
        if len(faces) <= target_faces * 1.2:
            break
        cells = int(cells * 0.8)
    # Each cluster's vertex is the mean of the vertices it merged.
    counts = np.bincount(cluster)[:, None]
    vertices = np.zeros((len(counts), 3))
    np.add.at(vertices, cluster, mesh.vertices)
    return trimesh.Trimesh(vertices=vertices / counts, faces=faces, process=True)


def _read_trimesh(path: Path) -> trimesh.Trimesh | np.ndarray:
    """A merged triangle mesh, or (for PLY files without faces) the vertex array."""
    declared = _declared_face_count(path)
    if declared is not None and declared > MAX_FACES:
        raise ObjectLoadError(
            f"{path}: {declared:,} faces is above the {MAX_FACES:,}-face limit; simplify it first"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(path, force=None, process=False)
    except Exception as error:  # trimesh raises many types for a damaged file
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ObjectLoadError(f"{path}: cannot be read as a mesh ({message})") from None
    if isinstance(loaded, trimesh.Scene):
        _check_scene_size(loaded, path)  # before dump() copies every instance
        parts = (
            [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        )
        if not parts:
            raise ObjectLoadError(f"{path}: the file holds no triangle mesh")
        loaded = trimesh.util.concatenate(parts)
    if isinstance(loaded, trimesh.PointCloud) and path.suffix.lower() == ".ply":
        return np.asarray(loaded.vertices, dtype=np.float64)
    if isinstance(loaded, trimesh.PointCloud):
        raise ObjectLoadError(f"{path}: the mesh has no faces")
    if not isinstance(loaded, trimesh.Trimesh):
        raise ObjectLoadError(f"{path}: the file holds no triangle mesh ({type(loaded).__name__})")
    if len(loaded.faces) == 0:
        if path.suffix.lower() == ".ply" and len(loaded.vertices) > 0:
            return np.asarray(loaded.vertices, dtype=np.float64)
        raise ObjectLoadError(f"{path}: the mesh has no faces")
    _check_faces(loaded, path)
    return loaded


def _check_scene_size(scene: trimesh.Scene, path: Path) -> None:
    """Refuse a scene whose instances (nodes placing a geometry) or total faces, counted as
    flattening would copy them, exceed the limits."""
    instances = scene.graph.nodes_geometry
    if len(instances) > MAX_SCENE_INSTANCES:
        raise ObjectLoadError(
            f"{path}: {len(instances):,} scene instances is above the "
            f"{MAX_SCENE_INSTANCES:,} limit; merge them first"
        )
    total = 0
    for node in instances:
        _, geometry_name = scene.graph[node]
        faces = getattr(scene.geometry.get(geometry_name), "faces", None)
        total += 0 if faces is None else len(faces)
    if total > MAX_FACES:
        raise ObjectLoadError(
            f"{path}: {total:,} faces (all instances) is above the {MAX_FACES:,}-face limit; "
            "simplify it first"
        )


def _check_faces(mesh: trimesh.Trimesh, path: Path) -> None:
    """Refuse more than :data:`MAX_FACES` faces, or faces naming vertices that do not exist."""
    faces = np.asarray(mesh.faces)
    if len(faces) > MAX_FACES:
        raise ObjectLoadError(
            f"{path}: {len(faces):,} faces is above the {MAX_FACES:,}-face limit; simplify it first"
        )
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise ObjectLoadError(f"{path}: faces are not vertex-index triangles")
    bad = (faces < 0) | (faces >= len(mesh.vertices))
    if bad.any():
        raise ObjectLoadError(
            f"{path}: {int(bad.any(axis=1).sum()):,} face(s) use vertices the file does not "
            f"have (it has {len(mesh.vertices):,})"
        )


def _finite_vertices(vertices: np.ndarray, path: Path) -> np.ndarray:
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ObjectLoadError(f"{path}: expected (N, 3) coordinates, got shape {vertices.shape}")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise ObjectLoadError(f"{path}: {int(bad.sum())} point(s) with NaN or inf coordinates")
    if not float(np.ptp(vertices, axis=0).max()) > 0.0:
        raise ObjectLoadError(f"{path}: all points coincide; the object has no size")
    return vertices


_PCD_SIZES = {"F": (4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}


def _check_pcd_fields(
    path: Path,
    fields: list[str],
    sizes: list[int],
    types: list[str],
    counts: list[int],
    n_points: int,
) -> None:
    """One SIZE, TYPE and COUNT per field, each a type numpy reads; x, y, z scalar fields."""
    if not len(fields) == len(sizes) == len(types) == len(counts):
        raise ObjectLoadError(
            f"{path}: PCD header lists {len(fields)} fields, {len(sizes)} sizes, "
            f"{len(types)} types and {len(counts)} counts"
        )
    for name, size, kind, count in zip(fields, sizes, types, counts, strict=True):
        if kind not in _PCD_SIZES or size not in _PCD_SIZES[kind]:
            raise ObjectLoadError(f"{path}: PCD field {name} has TYPE {kind} SIZE {size}")
        if not 1 <= count <= 4096:
            raise ObjectLoadError(f"{path}: PCD field {name} has COUNT {count}")
    if not {"x", "y", "z"} <= set(fields):
        raise ObjectLoadError(f"{path}: PCD has no x, y, z fields (fields: {' '.join(fields)})")
    if any(counts[fields.index(a)] != 1 for a in "xyz"):
        raise ObjectLoadError(f"{path}: PCD x, y and z must have COUNT 1")
    if not 0 <= n_points <= MAX_CLOUD_POINTS:
        raise ObjectLoadError(
            f"{path}: PCD declares {n_points:,} points (at most {MAX_CLOUD_POINTS:,})"
        )


def _parse_pcd(path: Path) -> np.ndarray:
    """x, y, z of a PCD file (ASCII or binary; binary_compressed is refused by name)."""
    data = path.read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = data.find(b"\n", offset)
        if end < 0:
            raise ObjectLoadError(f"{path}: PCD header has no DATA line")
        line = data[offset:end].decode("latin-1").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(v) for v in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(v) for v in header.get("COUNT", ["1"] * len(fields))]
        n_points = int(header.get("POINTS", header.get("WIDTH", ["0"]))[0])
        mode = header["DATA"][0].lower()
    except (KeyError, ValueError, IndexError) as error:
        raise ObjectLoadError(f"{path}: malformed PCD header ({error})") from None
    _check_pcd_fields(path, fields, sizes, types, counts, n_points)
    if mode == "ascii":
        try:
            table = np.loadtxt(data[offset:].decode("latin-1").splitlines(), ndmin=2)
        except ValueError as error:
            raise ObjectLoadError(f"{path}: malformed PCD data ({error})") from None
        if table.shape[1] != sum(counts):
            raise ObjectLoadError(
                f"{path}: PCD rows have {table.shape[1]} values, its fields declare {sum(counts)}"
            )
        columns = np.cumsum([0, *counts])
        return table[:, [columns[fields.index(a)] for a in "xyz"]]
    if mode == "binary":
        kinds = {"F": "f", "I": "i", "U": "u"}
        dtype = np.dtype(
            [
                (f"{name}", f"<{kinds[t]}{s}", (c,))
                for name, s, t, c in zip(fields, sizes, types, counts, strict=True)
            ]
        )
        available = (len(data) - offset) // dtype.itemsize
        if available < n_points:
            raise ObjectLoadError(f"{path}: PCD declares {n_points} points but holds {available}")
        records = np.frombuffer(data, dtype=dtype, count=n_points, offset=offset)
        return np.stack([records[a][:, 0] for a in "xyz"], axis=1).astype(np.float64)
    raise ObjectLoadError(f"{path}: PCD DATA {mode} is not supported (use ascii or binary)")


def load_point_cloud(path: str | Path) -> np.ndarray:
    """Read the points of a point-cloud file, in the file's own frame and units.

    Formats: PLY (vertices; faces ignored), PCD (ASCII and binary), XYZ/TXT (whitespace or
    comma separated, first three columns), NPY ((N, 3) array). Mesh files give their vertices.

    Returns:
        (N, 3) float64 finite points.

    Raises:
        ObjectLoadError: unreadable file, wrong shape, NaN values, or fewer than one point.
    """
    path = Path(path)
    _check_file(path)
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        points = _parse_pcd(path)
    elif suffix in (".xyz", ".txt"):
        try:
            text = path.read_text(encoding="utf-8").replace(",", " ")
            points = np.loadtxt(text.splitlines(), ndmin=2, comments="#")
        except (ValueError, UnicodeDecodeError) as error:
            raise ObjectLoadError(f"{path}: not a text point list ({error})") from None
        if points.shape[1] < 3:
            raise ObjectLoadError(f"{path}: expected at least 3 columns, got {points.shape[1]}")
        points = points[:, :3]
    elif suffix == ".npy":
        try:
            points = np.load(path, allow_pickle=False)
        except Exception as error:  # numpy raises several types for a damaged file
            raise ObjectLoadError(f"{path}: cannot be read as a .npy array ({error})") from None
        if not np.issubdtype(points.dtype, np.number):
            raise ObjectLoadError(f"{path}: expected a numeric array, got dtype {points.dtype}")
    elif suffix in MESH_SUFFIXES:
        loaded = _read_trimesh(path)
        points = loaded if isinstance(loaded, np.ndarray) else np.asarray(loaded.vertices)
    else:
        raise ObjectLoadError(f"{path}: unknown point-cloud format {suffix!r}")
    return _finite_vertices(points, path)


def y_up_to_z_up(vertices: np.ndarray) -> np.ndarray:
    """Rotate +90° about x: a y-up file (ShapeNet) becomes z-up; (x, y, z) → (x, -z, y)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    return np.stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]], axis=1)


def _attach_labels(obj: GraspObject, label_path: Path) -> None:
    """Attach a label file's face or point labels to ``obj`` if they fit its geometry."""
    from grasp_studio.objects.labels import check_labels_fit, label_points_in_scale, load_labels

    label_file = load_labels(label_path)
    same_faces = check_labels_fit(label_file, obj, label_path)  # counts checked there
    if obj.mesh is None:
        obj.point_labels = label_file.labels
    elif same_faces and label_file.face_labels is not None:
        obj.face_labels = label_file.face_labels
    else:
        # Labels carried by position: every face takes the label of the nearest label point.
        from scipy.spatial import cKDTree

        points = label_points_in_scale(label_file, obj)
        _, nearest = cKDTree(points).query(obj.mesh.triangles_center)
        obj.face_labels = label_file.labels[nearest]


def load_object(
    path: str | Path,
    *,
    up: Literal["auto", "z", "y"] = "auto",
    category: str | None = None,
    size: float | None = None,
    labels: str | Path | Literal["auto"] | None = "auto",
) -> GraspObject:
    """Load a mesh or point-cloud file as a :class:`GraspObject` in the resting frame.

    Args:
        path: OBJ, OFF, PLY, STL, GLB/GLTF mesh (scenes are merged) or PLY/PCD/XYZ/TXT/NPY
            point cloud.
        up: ``"y"`` rotates a y-up file (ShapeNetCore) to z-up; ``"auto"`` does so for files
            named ``model_normalized.*`` or under a ShapeNet-looking path, else keeps z up.
        category: Category; None guesses it from the path (ShapeNet synset or a word such as
            ``mug`` in the file name), else unknown.
        size: Longest side in metres; overrides the size rule of :func:`physical_size`.
        labels: Label file to attach; ``"auto"`` uses ``<stem>.labels.npz`` beside the file if
            it exists; None loads no labels.

    Raises:
        ObjectLoadError: unreadable, empty, faceless, non-finite or too large input.
    """
    path = Path(path)
    _check_file(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES + POINT_CLOUD_SUFFIXES:
        raise ObjectLoadError(
            f"{path}: unknown format {suffix!r} (meshes: {' '.join(MESH_SUFFIXES)}; "
            f"point clouds: {' '.join(POINT_CLOUD_SUFFIXES)})"
        )
    if up not in ("auto", "z", "y"):
        raise ObjectLoadError(f"up must be auto, z or y, got {up!r}")
    y_up = up == "y" or (up == "auto" and looks_like_shapenet(path))
    category = category if category is not None else guess_category(path)
    mesh: trimesh.Trimesh | None = None
    if suffix in MESH_SUFFIXES:
        loaded = _read_trimesh(path)
        if isinstance(loaded, np.ndarray):
            vertices = _finite_vertices(loaded, path)
        else:
            mesh = loaded
            vertices = _finite_vertices(mesh.vertices, path)
    else:
        vertices = load_point_cloud(path)
    if y_up:
        vertices = y_up_to_z_up(vertices)
    file_extent = float(np.ptp(vertices, axis=0).max())
    object_size = physical_size(category, file_extent, override=size)
    vertices = vertices * (object_size / file_extent)
    vertices = vertices + resting_offset(vertices)
    if mesh is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = trimesh.Trimesh(vertices=vertices, faces=mesh.faces, process=True)
            if len(mesh.faces) > DECIMATE_ABOVE_FACES:
                mesh = cluster_decimate(mesh, DECIMATE_ABOVE_FACES)
        if len(mesh.faces) == 0 or not mesh.area > 0.0:
            raise ObjectLoadError(f"{path}: the mesh has no faces with area")
    obj = GraspObject(
        name=path.stem if path.stem != "model_normalized" else path.parent.parent.name or path.stem,
        category=category,
        mesh=mesh,
        points=None if mesh is not None else vertices,
        face_labels=None,
        point_labels=None,
        size=object_size,
        source=str(path),
    )
    label_path = default_label_path(path) if labels == "auto" else labels
    if label_path is not None and Path(label_path).is_file():
        _attach_labels(obj, Path(label_path))
    elif labels not in ("auto", None):
        raise ObjectLoadError(f"{label_path}: no such label file")
    return obj


def list_object_files(folder: str | Path) -> list[Path]:
    """Mesh, point-cloud and label files directly in ``folder`` (sorted; hidden files skipped).

    Raises:
        ObjectLoadError: if ``folder`` is not a folder.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ObjectLoadError(f"{folder}: not a folder")
    suffixes = set(MESH_SUFFIXES + POINT_CLOUD_SUFFIXES)
    return sorted(
        p
        for p in folder.iterdir()
        if p.is_file()
        and not p.name.startswith(".")
        and (p.suffix.lower() in suffixes or p.name.endswith(LABEL_SUFFIX))
    )
