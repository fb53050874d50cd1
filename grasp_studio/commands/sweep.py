"""``grasp-studio sweep``: success rate against point density and noise, the paper's robustness
figure (Fig. 9)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from grasp_studio.commands.batch import (
    Group,
    ObjectSource,
    OutputOptions,
    TrialOptions,
    check_checkpoint,
    completed_trials,
    interrupted_exit,
    run_batch,
    run_settings,
    stop_on_interrupt,
)
from grasp_studio.errors import GraspStudioError
from grasp_studio.safe_files import atomic_write, atomic_write_text
from grasp_studio.simulation import BatchConfig

if TYPE_CHECKING:
    from grasp_studio.simulation import TrialResult


@dataclass(frozen=True)
class SweepConfig:
    """Every option of ``grasp-studio sweep``.

    Attributes:
        source: The objects.
        density: Comma-separated densities to test (noise 0).
        noise: Comma-separated noise σ in voxels of the 32³ grid to test (density 1).
        trial: What shapes each trial.
        batch: Seeds (the same trials at every setting), counts and workers.
        output: Where the records go: sweep.json and sweep.png besides the batch's files.
    """

    source: Annotated[ObjectSource, Group]
    density: str = "1.0,0.9,0.8,0.7,0.6,0.5"
    noise: str = "0,0.3,0.6,0.9"
    trial: Annotated[TrialOptions, Group] = TrialOptions()
    batch: Annotated[BatchConfig, Group] = BatchConfig()
    output: Annotated[OutputOptions, Group] = OutputOptions(out=Path("sweep"))

    def settings(self) -> list[tuple[str, float]]:
        """``(knob, value)`` of every batch: the densities, then the noise levels."""
        settings = [("density", v) for v in _float_list(self.density, "density")]
        settings += [("noise", v) for v in _float_list(self.noise, "noise")]
        if not settings:
            raise GraspStudioError("nothing to sweep: give --density and/or --noise values")
        return settings


def _float_list(text: str, name: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise GraspStudioError(f"--{name} must be comma-separated numbers, got {text!r}") from None
    return values


def sweep(config: Annotated[SweepConfig, Group]) -> None:
    """Robustness sweep (the paper's Fig. 9): success rate vs point density and vs noise.

    Ctrl-C stops cleanly as for trials: OUT/summary.json covers what finished (exit 130).

    Args:
        config: The options.
    """
    output, checkpoint, batch = config.output, config.trial.checkpoint, config.batch
    if output.out is None:
        raise GraspStudioError("sweep needs an --out folder")
    output.check()
    out = output.out
    loaded = config.source.load(checkpoint)
    settings = config.settings()
    check_checkpoint(checkpoint)
    from grasp_studio.simulation import TrialLog

    rows: dict[str, list[dict[str, object]]] = {"density": [], "noise": []}
    interrupted = False
    run_json = run_settings("sweep", config, loaded)
    with TrialLog(out, run_json, resume=output.resume) as log, stop_on_interrupt() as stop:
        for knob, value in settings:
            trial_config = config.trial.trial_config(
                density=value if knob == "density" else 1.0,
                noise=value if knob == "noise" else 0.0,
            )
            previous = [r for r in log.records if (r.get("knob"), r.get("value")) == (knob, value)]

            def keep(result: TrialResult, knob: str = knob, value: float = value) -> None:
                log.write({"knob": knob, "value": value, **result.to_dict()})

            summary = run_batch(
                loaded,
                checkpoint,
                trial_config,
                batch,
                label=f"{knob} {value:g}",
                stop=stop,
                completed=completed_trials(previous, loaded, batch),
                on_result=keep,
            )
            if summary.n_trials:
                rows[knob].append({"value": value, **summary.to_dict()})
            if summary.interrupted:
                interrupted = True
                break
    result = {
        "n_objects": len(loaded),
        "trials_per_object": batch.trials_per_object,
        "interrupted": interrupted,
        **rows,
    }
    atomic_write_text(out / "summary.json", json.dumps(result, indent=1))
    if not interrupted:
        atomic_write_text(out / "sweep.json", json.dumps(result, indent=1))
        plot_sweep(rows, out / "sweep.png")
    if output.json_output:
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
        interrupted_exit(
            out / "summary.json", done, len(settings) * len(loaded) * batch.trials_per_object
        )


# The paper's Fig. 9 as its text states it (the figure itself is not in the source): density
# 0.9 unchanged from Table I's 0.832, 0.6–0.8 about 20 points lower, 0.5 0.57; noise σ 0.3,
# 0.6, 0.9: 0.61, 0.57, 0.57.
PAPER_FIG9: dict[str, list[tuple[float, float]]] = {
    "density": [(1.0, 0.832), (0.9, 0.832), (0.8, 0.63), (0.7, 0.63), (0.6, 0.63), (0.5, 0.57)],
    "noise": [(0.0, 0.832), (0.3, 0.61), (0.6, 0.57), (0.9, 0.57)],
}


def plot_sweep(rows: dict[str, list[dict[str, object]]], path: Path) -> None:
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
