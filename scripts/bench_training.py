"""Time one training step and one inference per network and numeric setting (medians).

Reproduces the README's "training speed" table:

    python scripts/bench_training.py [--threads 2] [--repeats 5] [--json]

Settings: fp32, fp32 + channels_last_3d, bf16 autocast + channels_last_3d (bf16 only where the
CPU supports it natively, or on a GPU). Batch 16, random 32³ occupancy, BCE on logits.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from functools import partial

import numpy as np
import torch

from grasp_studio.networks import ARCHITECTURES, build_network, count_parameters
from grasp_studio.predict import cpu_has_fast_bf16, resolve_device


def _median_seconds(step: Callable[[], None], repeats: int) -> float:
    step()  # warm-up: oneDNN picks kernels on the first call
    times = []
    for _ in range(repeats):
        tick = time.perf_counter()
        step()
        times.append(time.perf_counter() - tick)
    return float(np.median(times))


def _train_step(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    loss_fn: torch.nn.Module,
    inputs: torch.Tensor,
    target: torch.Tensor,
    device_type: str,
    bf16: bool,
) -> None:
    with torch.autocast(device_type, dtype=torch.bfloat16, enabled=bf16):
        logits = model(inputs)
    loss = loss_fn(logits.float(), target)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def _infer(model: torch.nn.Module, inputs: torch.Tensor, device_type: str, bf16: bool) -> None:
    with torch.inference_mode(), torch.autocast(device_type, dtype=torch.bfloat16, enabled=bf16):
        model(inputs)


def main() -> None:
    """Print (or emit as JSON) the step and inference times."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    bf16_ok = device.type == "cuda" or cpu_has_fast_bf16()
    settings = [("fp32", False, False), ("fp32+channels_last", True, False)]
    if bf16_ok:
        settings.append(("bf16+channels_last", True, True))
    generator = torch.Generator().manual_seed(0)
    x = (torch.rand(16, 1, 32, 32, 32, generator=generator) > 0.9).float().to(device)
    y = (torch.rand(16, 1, 32, 32, 32, generator=generator) > 0.99).float().to(device)
    results: dict[str, dict[str, object]] = {}
    for architecture in ARCHITECTURES:
        row: dict[str, object] = {"parameters": count_parameters(build_network(architecture))}
        for name, channels_last, bf16 in settings:
            torch.manual_seed(0)
            model = build_network(architecture).to(device)
            fmt = torch.channels_last_3d if channels_last else torch.contiguous_format
            model = model.to(memory_format=fmt)
            inputs = x.contiguous(memory_format=fmt)
            optimizer = torch.optim.RMSprop(model.parameters(), lr=1e-3, alpha=0.9)
            loss_fn = torch.nn.BCEWithLogitsLoss()

            model.train()
            step = partial(_train_step, model, optimizer, loss_fn, inputs, y, device.type, bf16)
            row[f"{name}_train_step_s"] = _median_seconds(step, args.repeats)
            model.eval()
            infer = partial(_infer, model, inputs[:1], device.type, bf16)
            row[f"{name}_inference_ms"] = 1000 * _median_seconds(infer, args.repeats * 4)
        results[architecture] = row
    if args.json:
        print(json.dumps({"device": str(device), "threads": args.threads, **results}, indent=2))
        return
    print(f"device {device}, {args.threads} threads, batch 16, medians of {args.repeats}")
    for architecture, row in results.items():
        cells = ", ".join(
            f"{name}: step {row[f'{name}_train_step_s']:.2f} s / infer "
            f"{row[f'{name}_inference_ms']:.1f} ms"
            for name, _, _ in settings
        )
        print(f"{architecture:<8} {row['parameters']:>9,} params | {cells}")


if __name__ == "__main__":
    main()
