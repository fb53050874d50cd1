"""``grasp-studio finetune``: teach a network from painted label sets."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import tyro

from grasp_studio.commands import JsonFlag
from grasp_studio.finetune import FinetuneConfig, FinetuneProgress, user_networks_dir
from grasp_studio.resources import CHECKPOINT_DIR, DEFAULT_CHECKPOINT, DEFAULT_DATA


def finetune(
    *,
    labels: Path,
    checkpoint: Path = DEFAULT_CHECKPOINT,
    out: Annotated[
        Path | None,
        tyro.conf.arg(
            metavar="PATH",
            help_behavior_hint="(default: the studio's, ~/.local/share/grasp_studio/networks)",
        ),
    ] = None,
    eval: Annotated[
        Path | None,
        tyro.conf.arg(metavar="PATH", help_behavior_hint="(default: part of --labels)"),
    ] = None,
    data: Path = DEFAULT_DATA,
    json_output: JsonFlag = False,
    config: Annotated[FinetuneConfig, tyro.conf.arg(name="")] = FinetuneConfig(),
) -> None:
    """Fine-tune a network on label sets (objects with their .labels.npz), into a new checkpoint.

    Args:
        labels: Folder of meshes or point clouds with their .labels.npz beside them (label
            files alone, as the studio keeps them, count too).
        checkpoint: The network to start from; never written.
        out: Folder for the new checkpoint (named <parent>-taught-<k>.safetensors), or its
            .safetensors path; never the shipped checkpoints folder.
        eval: Label sets (or dataset-layout data) to measure the IoU on.
        data: The network's training data, replayed (its train split only) so the categories
            it knew are kept; skipped if missing or not what the network learnt from.
        json_output: Print one JSON object instead of text.
        config: Fine-tuning settings.
    """
    from grasp_studio.finetune import run_finetune

    last = [-1.0]

    def progress(report: FinetuneProgress) -> None:
        # Text mode: a line per phase and every tenth of the job on stderr.
        if json_output or (report.phase == "training" and report.fraction - last[0] < 0.1):
            return
        last[0] = report.fraction
        loss = "" if report.loss != report.loss else f", loss {report.loss:.4f}"
        print(
            f"{report.phase}: step {report.step}/{report.steps}{loss}, {report.seconds:.0f} s",
            file=sys.stderr,
        )

    result = run_finetune(
        labels,
        checkpoint=checkpoint,
        out=user_networks_dir() if out is None else out,
        eval_data=eval,
        replay_data=data,
        config=config,
        protected=(CHECKPOINT_DIR,),
        progress=progress,
    )
    if json_output:
        print(json.dumps(result.to_dict()))
        return
    print(
        f"learnt from {result.n_objects} label sets in {result.steps} steps "
        f"({result.train_seconds:.0f} s of {result.seconds:.0f} s); replay: {result.replay_note}"
    )
    print(
        f"IoU on {result.n_eval_objects} {result.evaluated_on} objects: "
        f"{result.iou_before:.3f} -> {result.iou_after:.3f}"
    )
    print(f"checkpoint: {result.checkpoint}")
