"""``grasp-studio sweep``: success rate against point density and noise, the paper's robustness
figure (Fig. 9)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from grasp_studio.commands import DEFAULT_CHECKPOINT, JsonFlag
from grasp_studio.commands.simulation import (
    _check_checkpoint,
    _checkpoint_digest,
    _completed_trials,
    _interrupted_exit,
    _run_batch,
    _stop_on_interrupt,
    _trial_config,
    load_trial_objects,
)
from grasp_studio.errors import GraspStudioError
from grasp_studio.files import atomic_write, atomic_write_text

if TYPE_CHECKING:
    from grasp_studio.simulation import TrialResult


def _float_list(text: str, name: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise GraspStudioError(f"--{name} must be comma-separated numbers, got {text!r}") from None
    return values


def sweep(
    *,
    objects: str,
    density: str = "1.0,0.9,0.8,0.7,0.6,0.5",
    noise: str = "0,0.3,0.6,0.9",
    trials_per_object: int = 1,
    per_category: int = 0,
    seed: int = 0,
    perception: Literal["cameras", "complete"] = "cameras",
    checkpoint: Path = DEFAULT_CHECKPOINT,
    planner: Literal["paper", "improved", "learned"] = "improved",
    graspable: Literal["learned", "learned+fallback", "geometry"] | None = None,
    denoise: bool = True,
    collision: Literal["voxels", "vhacd"] = "voxels",
    size: float | None = None,
    workers: int = 1,
    backend: Literal["local", "ray"] = "local",
    ray_address: str | None = None,
    json_output: JsonFlag = False,
    out: Path = Path("sweep"),
    resume: bool = False,
) -> None:
    """Robustness sweep (the paper's Fig. 9): success rate vs point density and vs noise.

    Ctrl-C stops cleanly as for trials: OUT/summary.json covers what finished (exit 130).

    Args:
        objects: As for trials (folder, file, dataset layout, generated / generated:K).
        density: Comma-separated densities to test (noise 0).
        noise: Comma-separated noise σ in voxels of the 32³ grid to test (density 1).
        trials_per_object: Trials per object and setting.
        per_category: Keep only the first M objects of each category (0: all).
        seed: Base seed (the same trials at every setting).
        perception: cameras or complete.
        checkpoint: Network checkpoint.
        planner: paper, improved or learned.
        graspable: learned, learned+fallback or geometry (as for trials).
        denoise: Clean the perceived points before voxelizing (as for trials).
        collision: voxels or vhacd.
        size: Longest side in metres for every object.
        workers: Parallel workers.
        backend: local or ray.
        ray_address: Ray cluster address.
        json_output: Print the sweep as one JSON object.
        out: Folder (created, or an existing one) for sweep.json and sweep.png, trials.jsonl
            (one line per trial, written as each ends) and run.json (the settings).
        resume: Run only the trials not yet in OUT/trials.jsonl (same settings).
    """
    if out.exists() and not out.is_dir():
        raise GraspStudioError(f"--out {out}: is a file, not a folder")
    loaded = load_trial_objects(objects, size=size, per_category=per_category)
    settings = [("density", v) for v in _float_list(density, "density")]
    settings += [("noise", v) for v in _float_list(noise, "noise")]
    if not settings:
        raise GraspStudioError("nothing to sweep: give --density and/or --noise values")
    _check_checkpoint(checkpoint)
    from grasp_studio.simulation.trial_log import TrialLog

    run_settings = {
        "command": "sweep",
        "objects": objects,
        "settings": settings,
        "trials_per_object": trials_per_object,
        "per_category": per_category,
        "seed": seed,
        "perception": perception,
        "checkpoint_sha256": _checkpoint_digest(checkpoint),
        "planner": planner,
        "graspable": graspable,
        "denoise": denoise,
        "collision": collision,
        "size": size,
    }
    rows: dict[str, list[dict[str, object]]] = {"density": [], "noise": []}
    interrupted = False
    with TrialLog(out, run_settings, resume=resume) as log, _stop_on_interrupt() as stop:
        for knob, value in settings:
            config = _trial_config(
                perception,
                value if knob == "density" else 1.0,
                value if knob == "noise" else 0.0,
                planner,
                collision,
                graspable=graspable,
                denoise=denoise,
            )
            previous = [r for r in log.records if (r.get("knob"), r.get("value")) == (knob, value)]

            def keep(result: TrialResult, knob: str = knob, value: float = value) -> None:
                log.write({"knob": knob, "value": value, **result.to_json()})

            summary = _run_batch(
                loaded,
                checkpoint,
                config,
                trials_per_object=trials_per_object,
                seed=seed,
                workers=workers,
                backend=backend,
                ray_address=ray_address,
                label=f"{knob} {value:g}",
                stop=stop,
                completed=_completed_trials(previous, loaded, trials_per_object, seed),
                on_result=keep,
            )
            if summary.n_trials:
                rows[knob].append({"value": value, **summary.to_json()})
            if summary.interrupted:
                interrupted = True
                break
    result = {
        "n_objects": len(loaded),
        "trials_per_object": trials_per_object,
        "interrupted": interrupted,
        **rows,
    }
    atomic_write_text(out / "summary.json", json.dumps(result, indent=1))
    if not interrupted:
        atomic_write_text(out / "sweep.json", json.dumps(result, indent=1))
        _plot_sweep(rows, out / "sweep.png")
    if json_output:
        print(json.dumps(result))
    else:
        print(f"{'knob':<9}{'value':>7}{'success':>10}{'trials':>8}")
        for knob, entries in rows.items():
            for entry in entries:
                print(
                    f"{knob:<9}{entry['value']:>7g}{entry['success_rate']:>10.3f}"
                    f"{entry['n_trials']:>8}"
                )
        if not interrupted:
            print(f"wrote {out / 'sweep.json'} and {out / 'sweep.png'}")
    if interrupted:
        done = sum(int(e["n_trials"]) for entries in rows.values() for e in entries)  # type: ignore[call-overload]
        _interrupted_exit(
            out / "summary.json", done, len(settings) * len(loaded) * trials_per_object
        )


# The paper's Fig. 9 as its text states it (the figure itself is not in the source): density
# 0.9 unchanged from Table I's 0.832, 0.6–0.8 about 20 points lower, 0.5 0.57; noise σ 0.3,
# 0.6, 0.9: 0.61, 0.57, 0.57.
PAPER_FIG9: dict[str, list[tuple[float, float]]] = {
    "density": [(1.0, 0.832), (0.9, 0.832), (0.8, 0.63), (0.7, 0.63), (0.6, 0.63), (0.5, 0.57)],
    "noise": [(0.0, 0.832), (0.3, 0.61), (0.6, 0.57), (0.9, 0.57)],
}


def _plot_sweep(rows: dict[str, list[dict[str, object]]], path: Path) -> None:
    """The sweep's success rates beside the paper's (:data:`PAPER_FIG9`), one panel per knob."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    labels = {"density": "point density (fraction kept)", "noise": "Gaussian noise σ (voxels)"}
    for axis, (knob, entries) in zip(axes, rows.items(), strict=True):
        axis.plot(
            [e["value"] for e in entries],
            [e["success_rate"] for e in entries],
            "o-",
            label="grasp_studio",
        )
        paper = PAPER_FIG9[knob]
        axis.plot(
            [v for v, _ in paper],
            [r for _, r in paper],
            "s--",
            color="grey",
            label="paper (its text; 0.6–0.8 ≈ −20 points)",
        )
        axis.set_xlabel(labels[knob])
        axis.set_ylim(0.0, 1.0)
        axis.grid(alpha=0.3)
        if knob == "density":
            axis.invert_xaxis()
    axes[0].set_ylabel("grasp success rate")
    axes[0].legend(loc="lower left", fontsize=8)
    figure.tight_layout()
    try:
        # The format is explicit: the temporary file's name does not end in .png.
        atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=120, format="png"))
    finally:
        plt.close(figure)
