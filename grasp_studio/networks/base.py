"""What every grasp network shares: the layout's defaults and the common base class."""

from __future__ import annotations

import torch
from torch import nn

from grasp_studio.errors import GraspStudioError
from grasp_studio.networks.names import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS, MAX_LEVELS

__all__ = ["DEFAULT_BASE_WIDTH", "DEFAULT_LEVELS", "MAX_LEVELS", "PRIOR_LOGIT", "GraspNet"]
# Start the head from the prior of a rare class (about 0.3 % of voxels are graspable) instead
# of 0.5 everywhere: otherwise the first epochs only learn to say "no" (Lin et al., focal-loss
# paper, sec. 3.3).
PRIOR_LOGIT = -5.8  # logit of 0.003


class GraspNet(nn.Module):
    """A network from a (B, 1, R, R, R) occupancy grid to (B, 1, R, R, R) graspable logits.

    Attributes:
        architecture: The name it is built and recorded under (see
            :data:`grasp_studio.networks.ARCHITECTURES`).
        base_width: Channels of the first stage; they double per level.
        levels: Number of down-sampling stages.
    """

    architecture: str
    sparse: bool = False

    def __init__(self, *, base_width: int, levels: int, dropout: float) -> None:
        super().__init__()
        if base_width < 1 or not 1 <= levels <= MAX_LEVELS:
            raise GraspStudioError(
                f"base_width must be positive and levels in [1, {MAX_LEVELS}], "
                f"got {base_width} and {levels}"
            )
        if not 0.0 <= dropout < 1.0:
            raise GraspStudioError(f"dropout must be in [0, 1), got {dropout}")
        self.base_width = base_width
        self.levels = levels

    @property
    def widths(self) -> list[int]:
        """Channels per level, the bottleneck last."""
        return [self.base_width * 2**i for i in range(self.levels + 1)]

    def probabilities(self, occupancy: torch.Tensor) -> torch.Tensor:
        """Sigmoid of :meth:`forward`: per-voxel probability of being graspable."""
        return torch.sigmoid(self.forward(occupancy))
