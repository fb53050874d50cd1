"""The grasp networks, by name: the paper's encoder-decoder, U-Net and Res-U-Net, each as a
sparse network on the occupied voxels (the default) and as the dense original.

Each maps a (B, 1, 32, 32, 32) occupancy grid to (B, 1, 32, 32, 32) graspable logits;
:func:`build_network` constructs one by its architecture name, which checkpoints record.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from grasp_studio.lazy import lazy_exports
from grasp_studio.networks.names import (
    ARCHITECTURE_NAMES,
    ARCHITECTURES,
    DEFAULT_BASE_WIDTH,
    DEFAULT_LEVELS,
    DENSE_ARCHITECTURES,
    MAX_LEVELS,
    SPARSE_ARCHITECTURES,
    Architecture,
    Precision,
)

if TYPE_CHECKING:
    from grasp_studio.networks.base import PRIOR_LOGIT, GraspNet
    from grasp_studio.networks.dense import (
        DenseGraspNet,
        EncoderDecoder,
        ResUNet,
        ResUNetPreActivation,
        UNet,
    )
    from grasp_studio.networks.registry import NETWORKS, build_network, count_parameters
    from grasp_studio.networks.sparse import (
        EMPTY_LOGIT,
        SparseEncoderDecoder,
        SparseGraspNet,
        SparseResUNet,
        SparseUNet,
    )

# The names that need torch, by module: imported on first use (settings and ``--help`` need
# only the names above).
_HOMES: dict[str, str] = {
    "PRIOR_LOGIT": "base",
    "GraspNet": "base",
    "DenseGraspNet": "dense",
    "EncoderDecoder": "dense",
    "ResUNet": "dense",
    "ResUNetPreActivation": "dense",
    "UNet": "dense",
    "NETWORKS": "registry",
    "build_network": "registry",
    "count_parameters": "registry",
    "EMPTY_LOGIT": "sparse",
    "SparseEncoderDecoder": "sparse",
    "SparseGraspNet": "sparse",
    "SparseResUNet": "sparse",
    "SparseUNet": "sparse",
}


__getattr__ = lazy_exports(__name__, _HOMES, globals())


__all__ = [
    "ARCHITECTURES",
    "ARCHITECTURE_NAMES",
    "DEFAULT_BASE_WIDTH",
    "DEFAULT_LEVELS",
    "DENSE_ARCHITECTURES",
    "EMPTY_LOGIT",
    "MAX_LEVELS",
    "NETWORKS",
    "PRIOR_LOGIT",
    "SPARSE_ARCHITECTURES",
    "Architecture",
    "DenseGraspNet",
    "EncoderDecoder",
    "GraspNet",
    "Precision",
    "ResUNet",
    "ResUNetPreActivation",
    "SparseEncoderDecoder",
    "SparseGraspNet",
    "SparseResUNet",
    "SparseUNet",
    "UNet",
    "build_network",
    "count_parameters",
]
