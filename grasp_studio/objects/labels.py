"""Label files (per-point and per-face graspable labels) and export to the paper's dataset layout.

A label file is a ``.npz`` archive (no pickles) with::

    points       (N, 3) float64   points in the object's resting frame, metres
    labels       (N,)   bool      graspable per point
    face_labels  (F,)   bool      optional, graspable per mesh face
    metadata     ()     str       JSON object (category, size, source, geometry, ...)

``metadata["geometry"]`` says what the labels belong to (:func:`geometry_fingerprint`): the
object's face and vertex counts and a hash of its faces, or its point count; a file written for
another object is refused (:func:`check_labels_fit`, the one check that loading an object, the
studio and the label sets of fine-tuning all make). Every metadata field a reader uses is
checked on load. Saving then loading gives back exactly the same arrays and metadata.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from grasp_studio.archives import LABEL_MEMBER_LIMIT, ArchiveError, load_npz
from grasp_studio.dataset import LABELS_SUFFIX, MODELS_SUFFIX
from grasp_studio.objects.records import (
    DATASET_POINTS,
    GraspObject,
    LabelFile,
    ObjectLoadError,
    check_name,
)
from grasp_studio.safe_files import atomic_write_all, atomic_write_bytes
from grasp_studio.voxelize import GRID_RESOLUTION, check_points, voxelize_points

# Label points may lie up to this many voxels from the object's surface and still count as
# its labels: the studio's samples and a re-sampled surface differ by well under one voxel,
# another object's points lie many voxels off somewhere.
FIT_TOLERANCE_VOXELS = 1.5
# Share of the label points (and of the object's surface) that must be that close.
FIT_QUANTILE = 0.95


def _bool_vector(values: np.ndarray, length: int | None, what: str) -> np.ndarray:
    array = np.asarray(values)
    if array.ndim != 1 or (length is not None and len(array) != length):
        expected = f"({length},)" if length is not None else "(N,)"
        raise ObjectLoadError(f"{what} must have shape {expected}, got {array.shape}")
    if array.dtype != bool and not np.isin(np.unique(array), (0, 1)).all():
        raise ObjectLoadError(f"{what} must be boolean (0/1)")
    return array.astype(bool)


def geometry_fingerprint(obj: GraspObject) -> dict[str, object]:
    """What identifies an object's geometry for its label file: ``n_faces``, ``n_vertices``
    and ``faces_sha256`` (the face index array; unchanged by scaling) of a mesh as loaded, or
    ``n_points`` of a point cloud."""
    if obj.mesh is not None:
        faces = np.ascontiguousarray(obj.mesh.faces, dtype=np.int64)
        return {
            "n_faces": len(faces),
            "n_vertices": len(obj.mesh.vertices),
            "faces_sha256": hashlib.sha256(faces.tobytes()).hexdigest(),
        }
    return {"n_points": 0 if obj.points is None else len(obj.points)}


def _describe_geometry(geometry: dict[str, object]) -> str:
    if "n_faces" in geometry:
        return f"{geometry['n_faces']} faces, {geometry.get('n_vertices')} vertices"
    return f"{geometry.get('n_points')} points"


def label_points_in_scale(label_file: LabelFile, obj: GraspObject) -> np.ndarray:
    """The label file's points in ``obj``'s scale.

    A label file stores its points at the size they were saved at (``metadata["size"]``); the
    object may be loaded at another (a ``--size`` given then).
    """
    stored = label_file.metadata.get("size")
    if isinstance(stored, (int, float)) and not isinstance(stored, bool) and stored > 0:
        return label_file.points * (obj.size / float(stored))
    return label_file.points


def _distance_quantile(points: np.ndarray, reference: np.ndarray) -> float:
    """The :data:`FIT_QUANTILE` quantile of the distance from ``points`` to ``reference``."""
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(reference).query(points)
    return float(np.quantile(distances, FIT_QUANTILE))


def check_labels_fit(label_file: LabelFile, obj: GraspObject, path: str | Path) -> bool:
    """Refuse a label file written for another object than ``obj``: the one fit check.

    With a geometry fingerprint, the counts must match; a file without one (written before
    it existed) is refused when its category contradicts the object. Either way face labels
    must count the object's faces and a point cloud's labels its points. Unless the
    fingerprint proves the faces the very same (same hash), the label points, in the object's
    scale, must also lie on the object and cover it (:data:`FIT_QUANTILE` of them within
    :data:`FIT_TOLERANCE_VOXELS` voxels, both ways).

    Returns:
        Whether the face labels may be used face by face: the file has face labels of this
        very mesh (same hash, or a file without a fingerprint whose face count fits). When
        False, labels are carried by position instead.

    Raises:
        ObjectLoadError: the labels belong to another object; one line that names the file,
            the labels' owner and ``obj``.
    """
    stored = label_file.metadata.get("geometry")
    expected = geometry_fingerprint(obj)
    owner = label_file.metadata.get("name") or label_file.metadata.get("object") or "another object"
    same_faces = False
    if isinstance(stored, dict):
        counts = [key for key in expected if key != "faces_sha256"]
        if any(stored.get(key) != expected[key] for key in counts):
            raise ObjectLoadError(
                f"{path}: labels of {owner} ({_describe_geometry(stored)}) do not fit "
                f"{obj.name} ({_describe_geometry(expected)})"
            )
        same_faces = obj.mesh is not None and stored.get("faces_sha256") == expected.get(
            "faces_sha256"
        )
    faces = label_file.face_labels
    if obj.mesh is not None and faces is not None and len(faces) != len(obj.mesh.faces):
        raise ObjectLoadError(
            f"{path}: face labels of {owner} ({len(faces)} faces) do not fit {obj.name} "
            f"({len(obj.mesh.faces)} faces)"
        )
    if obj.mesh is None and obj.points is not None and len(label_file.labels) != len(obj.points):
        raise ObjectLoadError(
            f"{path}: labels of {owner} ({len(label_file.labels)} points) do not fit "
            f"{obj.name} ({len(obj.points)} points)"
        )
    category = label_file.metadata.get("category")
    if (
        not isinstance(stored, dict)
        and category is not None
        and obj.category is not None
        and category != obj.category
    ):
        raise ObjectLoadError(
            f"{path}: labels of {owner} (a {category}) do not fit {obj.name} (a {obj.category})"
        )
    if same_faces:
        return faces is not None
    points = label_points_in_scale(label_file, obj)
    # A mesh is compared with a dense sample of its surface; a cloud with all its points.
    count = max(4 * len(points), 8192) if obj.mesh is not None else None
    surface, _ = obj.sample_points(count, seed=0)
    voxel = obj.size / GRID_RESOLUTION
    off = max(_distance_quantile(points, surface), _distance_quantile(surface, points))
    if off > FIT_TOLERANCE_VOXELS * voxel:
        raise ObjectLoadError(
            f"{path}: labels of {owner} do not lie on {obj.name} ({off / voxel:.1f} voxels apart)"
        )
    return obj.mesh is not None and faces is not None and not isinstance(stored, dict)


def _check_metadata(metadata: dict[str, object], path: Path) -> None:
    """One line for the first metadata field of the wrong kind (the fields readers use)."""

    def refuse(field: str, wanted: str) -> ObjectLoadError:
        return ObjectLoadError(
            f"{path}: metadata {field} must be {wanted}, got {metadata[field]!r}"
        )

    size = metadata.get("size")
    if "size" in metadata and not (
        isinstance(size, (int, float))
        and not isinstance(size, bool)
        and math.isfinite(size)
        and size > 0
    ):
        raise refuse("size", "a positive number of metres")
    for field in ("name", "object", "category", "source"):
        if metadata.get(field) is not None and not isinstance(metadata[field], str):
            raise refuse(field, "a string or null")
    parts = metadata.get("graspable_parts")
    if "graspable_parts" in metadata and not (
        isinstance(parts, list) and all(isinstance(p, str) for p in parts)
    ):
        raise refuse("graspable_parts", "a list of part names")
    geometry = metadata.get("geometry")
    if "geometry" in metadata:
        if not isinstance(geometry, dict):
            raise refuse("geometry", "an object of counts")
        for key in ("n_faces", "n_vertices", "n_points"):
            value = geometry.get(key)
            if key in geometry and (
                isinstance(value, bool) or not isinstance(value, int) or value < 0
            ):
                raise ObjectLoadError(
                    f"{path}: metadata geometry {key} must be a count, got {value!r}"
                )
        digest = geometry.get("faces_sha256")
        if "faces_sha256" in geometry and not isinstance(digest, str):
            raise ObjectLoadError(
                f"{path}: metadata geometry faces_sha256 must be a string, got {digest!r}"
            )


def save_labels(
    path: str | Path,
    points: np.ndarray,
    labels: np.ndarray,
    *,
    face_labels: np.ndarray | None = None,
    metadata: Mapping[str, object] | None = None,
    exclusive: bool = False,
) -> Path:
    """Write a label file atomically (temporary file, then rename; ``exclusive``: only if no
    file is at ``path``, see :func:`grasp_studio.safe_files.atomic_write`).

    Args:
        path: Destination, conventionally ``<object stem>.labels.npz`` beside the object file.
        points: (N, 3) finite points the labels refer to.
        labels: (N,) bool graspable per point.
        face_labels: (F,) bool per mesh face, optional.
        metadata: JSON-serialisable dict stored alongside.

    Returns:
        The path written.

    Raises:
        ObjectLoadError: wrong shapes, non-boolean labels, metadata that is not JSON.
        VoxelizeError: points of the wrong shape or with NaN (also a GraspStudioError).
    """
    data = label_file_bytes(points, labels, face_labels=face_labels, metadata=metadata)
    return atomic_write_bytes(Path(path), data, exclusive=exclusive)


def label_file_bytes(
    points: np.ndarray,
    labels: np.ndarray,
    *,
    face_labels: np.ndarray | None = None,
    metadata: Mapping[str, object] | None = None,
) -> bytes:
    """The bytes of the label file :func:`save_labels` writes (same arguments, same errors)."""
    points = check_points(points, name="label points")
    labels = _bool_vector(labels, len(points), "labels")
    arrays: dict[str, np.ndarray] = {"points": points, "labels": labels}
    if face_labels is not None:
        arrays["face_labels"] = _bool_vector(face_labels, None, "face_labels")
    try:
        arrays["metadata"] = np.array(json.dumps(dict(metadata or {}), sort_keys=True))
    except TypeError as error:
        raise ObjectLoadError(f"label metadata is not JSON-serialisable ({error})") from None
    buffer = io.BytesIO()
    np.savez_compressed(buffer, allow_pickle=False, **arrays)
    return buffer.getvalue()


def load_labels(path: str | Path) -> LabelFile:
    """Read a label file written by :func:`save_labels`.

    Raises:
        ObjectLoadError: missing, not a label file, or inconsistent arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise ObjectLoadError(f"{path}: no such label file")
    try:
        # Member by member, each size checked before it is inflated (decompression bombs).
        contents = load_npz(path, limit=LABEL_MEMBER_LIMIT)
    except ArchiveError as error:
        raise ObjectLoadError(f"not a label file: {error}") from None
    missing = {"points", "labels", "metadata"} - set(contents)
    if missing:
        raise ObjectLoadError(f"{path}: not a label file (missing {', '.join(sorted(missing))})")
    try:
        points = check_points(contents["points"], name=f"{path}: points")
        metadata = json.loads(str(contents["metadata"]))
    except (ValueError, TypeError) as error:
        raise ObjectLoadError(f"{path}: {error}") from None
    if not isinstance(metadata, dict):
        raise ObjectLoadError(f"{path}: metadata must be a JSON object")
    _check_metadata(metadata, path)
    labels = _bool_vector(contents["labels"], len(points), f"{path}: labels")
    face_labels = contents.get("face_labels")
    if face_labels is not None:
        face_labels = _bool_vector(face_labels, None, f"{path}: face_labels")
    return LabelFile(points=points, labels=labels, face_labels=face_labels, metadata=metadata)


def object_grids(
    obj: GraspObject | tuple[np.ndarray, np.ndarray], *, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy and graspable 32³ grids of a labelled object, by the paper's shift-and-resize.

    Args:
        obj: A labelled :class:`GraspObject`, or a ``(points, labels)`` pair.
        seed: Surface sampling seed for meshes.

    Raises:
        ObjectLoadError: if the object carries no labels.
    """
    if isinstance(obj, GraspObject):
        points, labels = obj.sample_points(seed=seed)
        name = obj.name
    else:
        points, labels = obj
        name = "points"
    if labels is None:
        raise ObjectLoadError(f"{name}: no graspable labels to export")
    labels = _bool_vector(labels, len(points), f"{name}: labels")
    grid = voxelize_points(points, resolution=GRID_RESOLUTION)
    graspable = np.zeros(GRID_RESOLUTION**3, dtype=bool)
    graspable[grid.point_index[labels]] = True
    return grid.occupancy, graspable.reshape(grid.occupancy.shape)


def export_dataset_layout(
    objects_with_labels: Iterable[GraspObject | tuple[np.ndarray, np.ndarray]],
    out_dir: str | Path,
    *,
    category: str,
    seed: int = 0,
) -> tuple[Path, Path]:
    """Write labelled objects as the dataset's ``{category}_point_cloud_*.npy`` pair.

    Each object is sampled and voxelized with the paper's shift-and-resize (longest side spans
    the 32 voxels); a voxel is graspable if any graspable point falls in it. The files hold
    float64 0/1 arrays (N, 32, 32, 32), like the published dataset, and are what
    :func:`grasp_studio.dataset.load_dataset` reads. Both are written atomically.

    Returns:
        ``(models_path, labels_path)``.

    Raises:
        ObjectLoadError: no objects, an unlabelled object, or an unsafe category name.
    """
    check_name(category, what="category")
    grids = [object_grids(obj, seed=seed) for obj in objects_with_labels]
    if not grids:
        raise ObjectLoadError("nothing to export: no labelled objects given")
    occupancy = np.stack([g[0] for g in grids]).astype(np.float64)
    graspable = np.stack([g[1] for g in grids]).astype(np.float64)
    out_dir = Path(out_dir)
    paths = []
    for suffix, array in ((MODELS_SUFFIX, occupancy), (LABELS_SUFFIX, graspable)):
        buffer = io.BytesIO()
        np.save(buffer, array, allow_pickle=False)
        paths.append(atomic_write_bytes(out_dir / f"{category}{suffix}", buffer.getvalue()))
    return paths[0], paths[1]


def save_object(
    obj: GraspObject,
    folder: str | Path,
    *,
    file_type: str = "obj",
    label_points: int = DATASET_POINTS,
) -> tuple[Path, Path | None]:
    """Write a mesh object as ``<name>.<file_type>`` plus ``<name>.labels.npz``, atomically.

    The label file holds the face labels and ``label_points`` labelled surface samples (for
    viewers that work on points), with metadata (category, size, source, graspable parts).
    :func:`~grasp_studio.objects.load_object` of the mesh file picks the labels up again.

    Returns:
        ``(mesh_path, label_path)``; ``label_path`` is None for an unlabelled object.

    Raises:
        ObjectLoadError: no mesh, or an unsafe object name or file type.
    """
    check_name(obj.name, what="object name")
    check_name(file_type, what="file type")
    if obj.mesh is None:
        raise ObjectLoadError(f"{obj.name}: only mesh objects can be saved as mesh files")
    folder = Path(folder)
    data = obj.mesh.export(file_type=file_type)
    if isinstance(data, str):
        data = data.encode()
    if not isinstance(data, bytes):  # trimesh answers a dict of files for some formats
        raise ObjectLoadError(f"{obj.name}: a .{file_type} export is several files, not one")
    mesh_path = folder / f"{obj.name}.{file_type}"
    if obj.face_labels is None:
        return atomic_write_bytes(mesh_path, data), None
    points, labels = obj.sample_points(label_points, seed=0)
    assert labels is not None  # the face labels label every sample
    # The fingerprint of the mesh as it will be loaded: reading a file merges duplicate
    # vertices, so the object in memory may count more than its file gives back.
    from grasp_studio.objects.loading import load_object

    with tempfile.TemporaryDirectory() as scratch:
        loaded = Path(scratch) / mesh_path.name
        loaded.write_bytes(data)
        geometry = geometry_fingerprint(load_object(loaded, size=obj.size, labels=None))
    metadata = {
        "name": obj.name,
        "category": obj.category,
        "size": obj.size,
        "source": obj.source,
        "graspable_parts": obj.graspable_parts,
        "geometry": geometry,
    }
    label_path = folder / f"{obj.name}.labels.npz"
    label_data = label_file_bytes(points, labels, face_labels=obj.face_labels, metadata=metadata)
    # Both or neither: a mesh without its labels would load as an unlabelled object.
    atomic_write_all([(label_path, label_data), (mesh_path, data)])
    return mesh_path, label_path
