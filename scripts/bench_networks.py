"""The dense network, the dense network on ONNX Runtime, and the sparse network, side by side.

In one run (``--candidate CKPT``: further sparse checkpoints beside them, e.g. one trained with
``--dense-levels``; ``--no-onnx``: without ONNX Runtime):

* forward latency at batch 1 (median over the grids and repeats), on the same test grids of
  the paper's dataset for every way, the ways taking turns grid by grid so that a busy
  machine's load falls on all of them alike; each way's ratio to the first sparse network;
* one training step at batch 16 (RMSprop, the training loss; ONNX Runtime only infers), on the
  same 16 grids for both networks;
* the test IoU (category mean) of each, on the test split its checkpoint records. When the two
  checkpoints record different splits (a network's seed also draws its split), each is scored
  on its own test models, and the report says so (``same_test_split``).

    python scripts/bench_networks.py [--threads 2] [--candidate CKPT ...] [--json]

Needs ``pip install onnxruntime onnx`` (the ``bench`` extra) unless ``--no-onnx``. Every figure
names the CPU.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from grasp_studio.checkpoints import CheckpointInfo, load_checkpoint, recorded_split
from grasp_studio.dataset import GraspDataset, load_dataset
from grasp_studio.evaluation import evaluate_probabilities
from grasp_studio.hardware import cpu_description, describe_cpu
from grasp_studio.networks import GraspNet
from grasp_studio.resources import DEFAULT_DATA
from grasp_studio.training import make_loss

ROOT = Path(__file__).resolve().parents[1]


def _median_ms(step: Callable[[], object], repeats: int, *, warmup: int = 1) -> float:
    for _ in range(warmup):
        step()
    times = []
    for _ in range(repeats):
        tick = time.perf_counter()
        step()
        times.append(time.perf_counter() - tick)
    return 1e3 * statistics.median(times)


def _as_input(grids: np.ndarray) -> torch.Tensor:
    x = torch.from_numpy(grids.astype(np.float32))[:, None]
    return x.contiguous(memory_format=torch.channels_last_3d)


def _torch_probabilities(model: GraspNet, grids: np.ndarray) -> np.ndarray:
    with torch.inference_mode():
        return np.concatenate(
            [
                model.probabilities(_as_input(grids[i : i + 16]))[:, 0].numpy()
                for i in range(0, len(grids), 16)
            ]
        )


def _onnx_session(model: GraspNet, folder: Path, threads: int) -> Any:
    import onnxruntime

    path = folder / "dense.onnx"
    # The TorchScript exporter: the dense network is plain convolutions, no dynamic control.
    torch.onnx.export(
        model,
        (torch.zeros(1, 1, 32, 32, 32),),
        str(path),
        dynamo=False,
        input_names=["occupancy"],
        output_names=["logits"],
        dynamic_axes={"occupancy": {0: "batch"}, "logits": {0: "batch"}},
        opset_version=17,
    )
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def _onnx_probabilities(session: Any, grids: np.ndarray) -> np.ndarray:
    logits = [
        session.run(None, {"occupancy": grids[i : i + 16, None].astype(np.float32)})[0][:, 0]
        for i in range(0, len(grids), 16)
    ]
    return 1.0 / (1.0 + np.exp(-np.concatenate(logits)))


def _train_step_ms(model: GraspNet, data: GraspDataset, repeats: int) -> float:
    batch = np.arange(16) % len(data)
    x, y = _as_input(data.occupancy[batch]), _as_input(data.graspable[batch])
    model.train()
    optimizer = torch.optim.RMSprop(model.parameters(), lr=1e-3, alpha=0.9)
    loss_fn = make_loss("bce+dice")

    def step() -> None:
        loss = loss_fn(model(x).float(), y)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    milliseconds = _median_ms(step, repeats)
    model.eval()
    return milliseconds


def _sparse_name(path: Path, info: CheckpointInfo) -> str:
    """A candidate's row name: the network, its dense levels if any, and the file."""
    dense = f", {info.dense_levels} dense levels" if info.dense_levels else ""
    return f"{info.architecture}{dense} ({path.name}), torch fp32"


def main() -> None:
    """Print (or emit as JSON) latency, training step and IoU for the three ways."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sparse", type=Path, default=ROOT / "checkpoints/resunet.safetensors")
    parser.add_argument(
        "--dense", type=Path, default=ROOT / "checkpoints/dense/resunet.safetensors"
    )
    parser.add_argument(
        "--candidate", type=Path, nargs="*", default=[], help="further sparse checkpoints"
    )
    parser.add_argument("--no-onnx", action="store_true", help="leave ONNX Runtime out")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--latency-grids", type=int, default=20, help="test grids timed")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per grid")
    parser.add_argument("--step-repeats", type=int, default=3, help="timed training steps")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    sparse, sparse_info = load_checkpoint(args.sparse)
    dense, dense_info = load_checkpoint(args.dense)
    data = load_dataset(args.data)
    sparse_split = recorded_split(args.sparse, sparse_info, data)
    dense_split = recorded_split(args.dense, dense_info, data)
    same_split = np.array_equal(sparse_split.test, dense_split.test)
    test = data.subset(dense_split.test)
    sparse_test = data.subset(sparse_split.test)
    # Spread over the categories: every k-th test grid (of the dense network's split).
    picks = np.linspace(0, len(test) - 1, min(args.latency_grids, len(test))).astype(int)
    grids = test.occupancy[picks]

    candidates = [(path, *load_checkpoint(path)) for path in args.candidate]
    with tempfile.TemporaryDirectory() as folder:
        ways: dict[str, tuple[Callable[[np.ndarray], np.ndarray], GraspDataset]] = {
            f"dense {dense_info.architecture}, torch fp32": (
                partial(_torch_probabilities, dense),
                test,
            ),
        }
        if not args.no_onnx:
            session = _onnx_session(dense, Path(folder), args.threads)
            ways[f"dense {dense_info.architecture}, ONNX Runtime fp32"] = (
                partial(_onnx_probabilities, session),
                test,
            )
        sparse_name = f"{sparse_info.architecture}, torch fp32"
        ways[sparse_name] = (partial(_torch_probabilities, sparse), sparse_test)
        trained = {sparse_name: sparse}
        for path, model, info in candidates:
            name = _sparse_name(path, info)
            own_test = data.subset(recorded_split(path, info, data).test)
            ways[name] = (partial(_torch_probabilities, model), own_test)
            trained[name] = model
        latencies: dict[str, list[float]] = {name: [] for name in ways}
        for grid in grids:
            for name, (infer, _) in ways.items():
                latencies[name].append(_median_ms(partial(infer, grid[None]), args.repeats))
        report: dict[str, Any] = {}
        for name, (infer, own_test) in ways.items():
            iou = evaluate_probabilities(infer(own_test.occupancy), own_test)
            report[name] = {
                "forward_ms_batch1": statistics.median(latencies[name]),
                "forward_ratio_to_sparse": statistics.median(
                    mine / theirs
                    for mine, theirs in zip(latencies[name], latencies[sparse_name], strict=True)
                ),
                "test_iou": iou.mean_iou,
                "test_iou_per_category": iou.per_category,
            }
    report[f"dense {dense_info.architecture}, torch fp32"]["train_step_ms_batch16"] = (
        _train_step_ms(dense, test, args.step_repeats)
    )
    for name, model in trained.items():
        report[name]["train_step_ms_batch16"] = _train_step_ms(model, test, args.step_repeats)
    cpu = cpu_description()
    result = {
        "cpu": cpu,
        "threads": args.threads,
        "precision": "fp32",
        "latency_grids": len(grids),
        "same_test_split": bool(same_split),
        "split_seeds": {"dense": dense_split.seed, "sparse": sparse_split.seed},
        "ways": report,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"{describe_cpu(cpu)}, {args.threads} threads, fp32; {len(grids)} test grids")
    if not same_split:
        print("the checkpoints record different splits: each test IoU is on its own test models")
    print(f"{'':<56}{'forward ms':>12}{'÷ sparse':>10}{'step ms':>10}{'test IoU':>10}")
    for name, row in report.items():
        step = row.get("train_step_ms_batch16")
        print(
            f"{name:<56}{row['forward_ms_batch1']:>12.1f}{row['forward_ratio_to_sparse']:>10.2f}"
            f"{'—' if step is None else f'{step:.0f}':>10}{row['test_iou']:>10.3f}"
        )


if __name__ == "__main__":
    main()
