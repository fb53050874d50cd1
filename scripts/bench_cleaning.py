"""The cloud cleaning of this tree against an earlier commit's, timed interleaved in one process.

The earlier ``grasp_studio/denoise.py`` is read with ``git show REF:grasp_studio/denoise.py``
(default: df9327e, the k-d tree cleaning) and run beside :func:`grasp_studio.denoise
.denoise_points` on the sample objects' 20 000-point clouds, clean and with the trials'
``--noise 0.9``. Prints one JSON object of medians (ms)::

    python scripts/bench_cleaning.py [--ref df9327e] [--repeats 10]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from grasp_studio.commands import SAMPLE_OBJECTS
from grasp_studio.commands.planning import _sample_object_points
from grasp_studio.denoise import denoise_points
from grasp_studio.hardware import cpu_description
from grasp_studio.simulation.perception import degrade_points

REPO = Path(__file__).resolve().parents[1]


def load_old(ref: str) -> object:
    """The module ``grasp_studio/denoise.py`` at commit ``ref``."""
    source = subprocess.run(
        ["git", "show", f"{ref}:grasp_studio/denoise.py"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    folder = Path(tempfile.mkdtemp(prefix="old-denoise-"))
    path = folder / "old_denoise.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("old_denoise", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["old_denoise"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ref", default="df9327e")
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    old = load_old(args.ref)
    clouds = _sample_object_points(SAMPLE_OBJECTS, 20_000)
    report: dict[str, object] = {"ref": args.ref, "n_points": 20_000, "objects": list(clouds)}
    for variant, noise in (("clean", 0.0), ("noise 0.9", 0.9)):
        ours, theirs = [], []
        for points in clouds.values():
            cloud = degrade_points(points, density=1.0, noise=noise, rng=np.random.default_rng(0))
            for _ in range(2):  # warm-up
                denoise_points(cloud, table_z=0.0)
                old.denoise_points(cloud, table_z=0.0)  # type: ignore[attr-defined]
            for _ in range(args.repeats):
                tick = time.perf_counter()
                denoise_points(cloud, table_z=0.0)
                ours.append((time.perf_counter() - tick) * 1e3)
                tick = time.perf_counter()
                old.denoise_points(cloud, table_z=0.0)  # type: ignore[attr-defined]
                theirs.append((time.perf_counter() - tick) * 1e3)
        report[variant] = {
            "this_tree_ms": round(statistics.median(ours), 2),
            "ref_ms": round(statistics.median(theirs), 2),
            "n": len(ours),
        }
    report["cpu"] = cpu_description()
    report["load_average"] = os.getloadavg()
    print(json.dumps(report))


if __name__ == "__main__":
    main()
