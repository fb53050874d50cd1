from __future__ import annotations

import numpy as np
import pytest
import torch

from grasp_studio.networks import (
    ARCHITECTURES,
    EMPTY_LOGIT,
    SPARSE_ARCHITECTURES,
    EncoderDecoder,
    ResUNet,
    ResUNetPreActivation,
    UNet,
    build_network,
    count_parameters,
)
from grasp_studio.networks.dense import PreActivationResidualBlock
from tests.conftest import make_rod_model

# Parameter counts at the shipped width (16) and depth (3); the README quotes them.
EXPECTED_PARAMETERS = {
    "sparse-resunet": 1_465_985,
    "sparse-unet": 1_444_497,
    "sparse-encdec": 1_299_345,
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


@pytest.mark.parametrize(
    "architecture", ["sparse-resunet", "sparse-unet", "sparse-encdec", "resunet-pre", "unet"]
)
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


@pytest.mark.parametrize("architecture", SPARSE_ARCHITECTURES)
@pytest.mark.parametrize("case", ["empty", "single voxel", "full"])
def test_sparse_networks_on_extreme_grids(architecture: str, case: str) -> None:
    torch.manual_seed(0)
    model = build_network(architecture, base_width=4).eval()  # type: ignore[arg-type]
    grid = torch.zeros(1, 1, 32, 32, 32)
    if case == "single voxel":
        grid[0, 0, 3, 17, 30] = 1
    elif case == "full":
        grid[:] = 1
    with torch.no_grad():
        logits = model(grid)
    assert logits.shape == (1, 1, 32, 32, 32) and torch.isfinite(logits).all()
    empty = grid == 0
    # Empty voxels are never graspable; occupied ones get the network's own answer.
    assert torch.all(logits[empty] == EMPTY_LOGIT)
    assert torch.all(logits[~empty] > EMPTY_LOGIT)


def test_sparse_prediction_ignores_what_happens_elsewhere_in_the_batch() -> None:
    torch.manual_seed(0)
    model = build_network("sparse-unet", base_width=4).eval()
    rng = np.random.default_rng(1)
    grids = torch.from_numpy(rng.random((2, 1, 32, 32, 32)) < 0.05).float()
    with torch.no_grad():
        together = model(grids)
        alone = model(grids[1:])
    assert torch.allclose(together[1:], alone, atol=1e-5)


@pytest.mark.parametrize("architecture", SPARSE_ARCHITECTURES)
def test_the_first_sparse_block_sees_the_shape(architecture: str) -> None:
    # The input is the constant 1 at every occupied site: a block that batch-normalized it
    # first would zero it and answer the same at every site, whatever the shape around it.
    from grasp_studio.networks.sparse_conv import SparseVoxels

    torch.manual_seed(0)
    model = build_network(architecture, base_width=4).train()  # type: ignore[arg-type]
    grids = torch.from_numpy(np.random.default_rng(0).random((2, 1, 32, 32, 32)) < 0.05)
    sites = SparseVoxels.from_dense(grids.float())
    features = model.encoder[0](torch.ones(sites.n_sites, 1), sites)
    assert features.std(dim=0).min() > 1e-3


@pytest.mark.parametrize("architecture", SPARSE_ARCHITECTURES)
def test_folded_inference_path_equals_the_layers(architecture: str) -> None:
    # Eval mode with gradients off folds the batch norms into the convolutions; with
    # gradients on the layers run as written. Both must agree, also after the weights change.
    torch.manual_seed(0)
    model = build_network(architecture, base_width=4)  # type: ignore[arg-type]
    grids = torch.from_numpy(np.random.default_rng(2).random((2, 1, 32, 32, 32)) < 0.05).float()
    model.train()
    model(grids)  # running statistics away from their initial 0 / 1
    model.eval()
    for step in range(2):
        layers = model(grids).detach()
        with torch.inference_mode():
            folded = model(grids)
        occupied = grids > 0
        assert torch.allclose(folded[occupied], layers[occupied], atol=1e-4, rtol=1e-4)
        if step == 0:  # an in-place update, as an optimizer makes: the folded weights follow
            with torch.no_grad():
                for parameter in model.parameters():
                    parameter.mul_(1.1)


@pytest.mark.parametrize("dense_levels", [1, 2])
def test_dense_levels_keep_the_weights_and_the_folded_path(dense_levels: int) -> None:
    torch.manual_seed(0)
    model = build_network("sparse-resunet", base_width=4, dense_levels=dense_levels)
    sparse = build_network("sparse-resunet", base_width=4)
    assert count_parameters(model) == count_parameters(sparse)
    grids = torch.from_numpy(np.random.default_rng(3).random((2, 1, 32, 32, 32)) < 0.05).float()
    model.train()
    model(grids)
    model.eval()
    layers = model(grids).detach()
    with torch.inference_mode():
        folded = model(grids)
    occupied = grids > 0
    assert torch.allclose(folded[occupied], layers[occupied], atol=1e-4, rtol=1e-4)
    assert torch.all(folded[~occupied] == EMPTY_LOGIT)


@pytest.mark.parametrize("dense_levels", [0, 1])
def test_context_crosses_empty_space_only_at_dense_levels(dense_levels: int) -> None:
    # Two blocks whose 4³ cells are two apart, with only empty cells between them: a sparse
    # bottleneck never connects them, a dense one (two 3×3×3 convolutions) does.
    torch.manual_seed(0)
    model = build_network("sparse-unet", base_width=4, dense_levels=dense_levels)
    alone = torch.zeros(1, 1, 32, 32, 32)
    alone[0, 0, 2:6, 2:6, 2:6] = 1
    both = alone.clone()
    both[0, 0, 18:22, 18:22, 18:22] = 1
    for norm in model.modules():
        if isinstance(norm, torch.nn.modules.batchnorm._BatchNorm):
            norm.momentum = None  # one pass sets the statistics of real activations
    model.train()(both)
    model.eval()
    with torch.no_grad():
        near = alone > 0
        changed = (model(alone)[near] - model(both)[near]).abs().max().item()
    assert (changed > 1e-2) if dense_levels else (changed == 0.0)


def test_dense_levels_are_refused_on_dense_networks_and_past_the_finest_level() -> None:
    with pytest.raises(ValueError, match="dense_levels applies to the sparse networks"):
        build_network("resunet-pre", dense_levels=1)
    with pytest.raises(ValueError, match="dense_levels must be in"):
        build_network("sparse-resunet", levels=3, dense_levels=4)
