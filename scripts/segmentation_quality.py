"""How well each clustering splits built clutter scenes into objects, against the simulator's ids.

Builds scenes ``seed … seed + scenes - 1`` as a clearing round does (VGN's objects at their real
sizes, 5 per scene), renders them with the trials' cameras and clusters each cloud with every
method of :mod:`grasp_studio.segmentation`. Per visible object (at least 30 points above the
table) it counts:

- ``alone``: its segment (the one holding most of its points) is at least 90 % this object and
  holds at least 70 % of its points;
- ``merged``: that segment is less than 90 % this object (it holds another one too);
- ``split``: that segment is pure but holds less than 70 % of the object, or the object is
  mostly noise.

Prints one JSON object per method::

    python scripts/segmentation_quality.py --objects ../shared/data/vgn-objects/pile/train \\
        --layout pile --scenes 22 --seed 1000
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from typing import get_args

import numpy as np

from grasp_studio.commands import DEFAULT_CHECKPOINT
from grasp_studio.commands.batch import ObjectSource
from grasp_studio.segmentation import (
    ClusterMethod,
    Segmentation,
    SegmentationConfig,
    above_table,
    segment_scene,
)
from grasp_studio.simulation import ClutterConfig, SceneConfig
from grasp_studio.simulation.clutter_round import SceneWorld
from grasp_studio.simulation.perception import render_points


@dataclass
class Counts:
    objects: int = 0
    alone: int = 0
    merged: int = 0
    split: int = 0
    segments: int = 0

    def add(self, segmentation: Segmentation, ids: np.ndarray, visible: np.ndarray) -> None:
        labels = segmentation.labels
        self.segments += segmentation.n_segments
        bodies, counts = np.unique(ids[visible & (ids >= 0)], return_counts=True)
        for body in bodies[counts >= 30]:
            mine = visible & (ids == body)
            segments, held = np.unique(labels[mine], return_counts=True)
            main = segments[np.argmax(held)]
            self.objects += 1
            if main < 0:
                self.split += 1
                continue
            purity = float((ids[labels == main] == body).mean())
            if purity < 0.9:
                self.merged += 1
            elif held.max() >= 0.7 * mine.sum():
                self.alone += 1
            else:
                self.split += 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", required=True)
    parser.add_argument("--layout", choices=("pile", "packed"), default="pile")
    parser.add_argument("--scenes", type=int, default=22)
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args()
    objects = ObjectSource(objects=args.objects, split=None, size=0.0).load(DEFAULT_CHECKPOINT)
    config = ClutterConfig(scene=SceneConfig(layout=args.layout, n_objects=5))
    methods: tuple[str, ...] = get_args(ClusterMethod)
    counts = {m: Counts() for m in methods}
    for seed in range(args.seed, args.seed + args.scenes):
        world = SceneWorld(config.trial)
        try:
            world.build(objects, seed=seed, config=config.scene)
            points, ids, views = render_points(
                world.client, config.trial.cameras, table_z=config.trial.table_z
            )
            ids = np.where(ids == world.table, -1, ids)
        finally:
            world.close()
        eyes = np.repeat([v.eye for v in views], [v.n_points for v in views], axis=0)
        for method in methods:
            segmenter = SegmentationConfig(method=method)  # type: ignore[arg-type]
            visible = above_table(points, table_z=config.trial.table_z, config=segmenter)
            segmentation = segment_scene(
                points, table_z=config.trial.table_z, config=segmenter, viewpoints=eyes
            )
            counts[method].add(segmentation, ids, visible)
    for method, c in counts.items():
        print(json.dumps({"method": method, "scenes": args.scenes, **c.__dict__}))


if __name__ == "__main__":
    main()
