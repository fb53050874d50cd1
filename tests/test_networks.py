from __future__ import annotations

import numpy as np
import pytest
import torch

from grasp_studio.dataset import dihedral_transform
from grasp_studio.networks import (
    ARCHITECTURES,
    EncoderDecoder,
    PreActivationResidualBlock,
    ResUNet,
    ResUNetPreActivation,
    UNet,
    build_network,
    count_parameters,
    grid_coordinates,
)
from tests.conftest import make_rod_model

# Parameter counts at the shipped width (16) and depth (3); the README quotes them.
EXPECTED_PARAMETERS = {
    "resunet": 1_423_489,
    "unet": 1_401_265,
    "encdec": 1_256_113,
    "resunet-pre": 1_422_755,
}


@pytest.mark.parametrize("architecture", ARCHITECTURES)
def test_output_shape_and_parameter_count(architecture: str) -> None:
    model = build_network(architecture)  # type: ignore[arg-type]
    model.eval()
    with torch.no_grad():
        out = model(torch.zeros(2, 1, 32, 32, 32))
        probabilities = model.probabilities(torch.zeros(1, 1, 32, 32, 32))
    assert out.shape == (2, 1, 32, 32, 32)
    assert probabilities.min() >= 0 and probabilities.max() <= 1
    assert count_parameters(model) == EXPECTED_PARAMETERS[architecture]


def test_coordinate_channels_widen_only_the_first_convolution() -> None:
    plain = build_network("resunet-pre")
    with_coordinates = build_network("resunet-pre", coordinate_channels=True)
    # Two more input channels: 2 × 27 weights per filter of the first convolution and 2 per
    # filter of the first unit's 1×1×1 projection shortcut (16 filters each), plus a scale and
    # a shift each in the batch norm that pre-activates the input.
    extra = 16 * (2 * 27 + 2) + 2 * 2
    assert count_parameters(with_coordinates) - count_parameters(plain) == extra
    with_coordinates.eval()
    with torch.no_grad():
        out = with_coordinates(torch.zeros(3, 1, 16, 16, 16))
    assert out.shape == (3, 1, 16, 16, 16)


def test_coordinate_channels_are_height_and_radius_unchanged_by_the_symmetries() -> None:
    channels = grid_coordinates(torch.zeros(2, 1, 32, 32, 32))
    assert channels.shape == (2, 2, 32, 32, 32)
    height, radius = channels[0, 0].numpy(), channels[0, 1].numpy()
    assert height[5, 9, 0] == -1 and height[20, 3, 31] == 1  # the last axis is z
    assert radius.min() > 0 and np.isclose(radius.max(), 1.0)  # centre 15.5 is no voxel
    assert np.isclose(radius[0, 0, 7], radius[31, 31, 12])
    for element in range(8):
        for channel in (height, radius):
            assert np.allclose(dihedral_transform(channel, element), channel)


def test_skip_connections_are_what_distinguishes_them() -> None:
    assert not EncoderDecoder.uses_skips and UNet.uses_skips and ResUNet.uses_skips
    resunet_blocks = [
        m for m in ResUNet(base_width=4).modules() if type(m).__name__ == "ResidualBlock"
    ]
    unet_blocks = [m for m in UNet(base_width=4).modules() if type(m).__name__ == "ResidualBlock"]
    assert len(resunet_blocks) == 7 and not unet_blocks
    assert ResUNetPreActivation.uses_skips
    pre_activation_blocks = [
        m
        for m in ResUNetPreActivation(base_width=4).modules()
        if type(m).__name__ == "PreActivationResidualBlock"
    ]
    assert len(pre_activation_blocks) == 7


def test_pre_activation_unit_ends_with_the_sum() -> None:
    # Nothing after the addition: a unit whose body is zeroed passes its input through.
    identity = PreActivationResidualBlock(8, 8)
    torch.nn.init.zeros_(identity.body[-1].weight)
    x = torch.randn(1, 8, 4, 4, 4)
    assert torch.equal(identity.eval()(x), x)


def test_unknown_architecture_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown architecture"):
        build_network("vgg")  # type: ignore[arg-type]


@pytest.mark.parametrize("architecture", ["resunet", "resunet-pre", "unet"])
def test_overfits_two_samples(architecture: str) -> None:
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny net: one thread is faster and robust on a busy machine
    rng = np.random.default_rng(0)
    # Two models at 16³ (a quarter of the voxels of 32³, same code path): keeps the test fast.
    pairs = [make_rod_model(rng) for _ in range(2)]
    x = torch.from_numpy(np.stack([p[0][::2, ::2, ::2] for p in pairs]).astype(np.float32))
    y = torch.from_numpy(np.stack([p[1][::2, ::2, ::2] for p in pairs]).astype(np.float32))
    x, y = x[:, None], y[:, None]
    model = build_network(architecture, base_width=4, levels=2)  # type: ignore[arg-type]
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    for _ in range(60):
        optimizer.zero_grad()
        loss = loss_fn(model(x), y)
        loss.backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        predicted = model(x) > 0
    torch.set_num_threads(threads)
    truth = y > 0.5
    iou = float((predicted & truth).sum() / (predicted | truth).sum())
    assert iou > 0.9
