"""The object layer: object records, loading user files, generated objects, labels, dataset grids.

Every object is a :class:`GraspObject` in the resting frame (z up, metres, centred in x/y, lowest
point at z = 0) at a physical size given by :func:`physical_size`.
"""

from grasp_studio.objects.generator import GENERATED_CATEGORIES, generate_object
from grasp_studio.objects.grid_mesh import (
    dataset_split_objects,
    grid_to_object,
    load_dataset_objects,
)
from grasp_studio.objects.labels import (
    check_labels_fit,
    export_dataset_layout,
    geometry_fingerprint,
    label_points_in_scale,
    load_labels,
    object_grids,
    save_labels,
    save_object,
)
from grasp_studio.objects.loading import (
    MESH_SUFFIXES,
    POINT_CLOUD_SUFFIXES,
    guess_category,
    list_object_files,
    load_object,
    load_point_cloud,
)
from grasp_studio.objects.records import (
    DATASET_POINTS,
    DEFAULT_SIZES,
    KNOWN_CATEGORIES,
    LABEL_SUFFIX,
    NOVEL_CATEGORIES,
    GraspObject,
    LabelFile,
    ObjectLoadError,
    check_name,
    default_label_path,
    physical_size,
)

__all__ = [
    "DATASET_POINTS",
    "DEFAULT_SIZES",
    "GENERATED_CATEGORIES",
    "KNOWN_CATEGORIES",
    "LABEL_SUFFIX",
    "MESH_SUFFIXES",
    "NOVEL_CATEGORIES",
    "POINT_CLOUD_SUFFIXES",
    "GraspObject",
    "LabelFile",
    "ObjectLoadError",
    "check_labels_fit",
    "check_name",
    "dataset_split_objects",
    "default_label_path",
    "export_dataset_layout",
    "generate_object",
    "geometry_fingerprint",
    "grid_to_object",
    "guess_category",
    "label_points_in_scale",
    "list_object_files",
    "load_dataset_objects",
    "load_labels",
    "load_object",
    "load_point_cloud",
    "object_grids",
    "physical_size",
    "save_labels",
    "save_object",
]
