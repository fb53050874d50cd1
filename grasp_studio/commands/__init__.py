"""Command-line entry points: thin wiring of the stages, one module per area.

Light enough for ``--help``: the stages (torch, trimesh, pybullet) are imported only when a
command runs. Shared defaults: :mod:`grasp_studio.resources`; shared batch options:
:mod:`grasp_studio.commands.batch`.
"""

from __future__ import annotations

from typing import Annotated

import tyro

# The shared defaults live in grasp_studio.resources (the studio reads them too); re-exported
# for the command modules that name them from here.
from grasp_studio.resources import (
    CHECKPOINT_DIR,
    DEFAULT_CHECKPOINT,
    DEFAULT_DATA,
    SAMPLE_OBJECTS,
    SHIPPED_NETWORKS,
)

# ``--json`` for the commands that can print one JSON object.
JsonFlag = Annotated[bool, tyro.conf.arg(name="json")]

__all__ = [
    "CHECKPOINT_DIR",
    "DEFAULT_CHECKPOINT",
    "DEFAULT_DATA",
    "SAMPLE_OBJECTS",
    "SHIPPED_NETWORKS",
    "JsonFlag",
]
