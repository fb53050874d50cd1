#!/usr/bin/env bash
# Every figure of the README's result tables, sequential so that each has the two cores to
# itself. Usage: bash docs/measurements/run_all.sh [OUT]   (default OUT: runs/final)
set -u
cd "$(dirname "$0")/../.."
F=${1:-runs/final}
DATA=../shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip
mkdir -p "$F"
log() { echo "[$(date +%H:%M:%S)] $*" >> "$F/progress.log"; }
log start
for a in resunet unet encdec; do
  for s in train val test; do
    grasp-studio eval --checkpoint checkpoints/$a.safetensors --data $DATA --split $s --json \
      > "$F/eval_${a}_$s.json" 2>> "$F/errors.log"
  done
done
grasp-studio eval --checkpoint checkpoints/resunet.safetensors --data $DATA --split test \
  --precision fp32 --json > "$F/eval_resunet_test_fp32.json" 2>> "$F/errors.log"
log eval done
# The test-split models of the dataset, in the dataset layout: never seen in training.
TEST_SPLIT=$(mktemp -d)
python - "$TEST_SPLIT" <<'PY'
import sys
from pathlib import Path

import numpy as np

from grasp_studio.checkpoints import read_checkpoint_info
from grasp_studio.dataset import Split, load_dataset

info = read_checkpoint_info("checkpoints/resunet.safetensors")
data = load_dataset("../shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip")
test = data.subset(Split.from_dict(info.split).test)
out = Path(sys.argv[1]) / "dataset"
out.mkdir(parents=True, exist_ok=True)
for c in test.category_names:
    m = np.asarray(test.categories) == c
    np.save(out / f"{c}_point_cloud_models.npy", test.occupancy[m].astype(np.float64))
    np.save(out / f"{c}_point_cloud_grasp_affordance.npy", test.graspable[m].astype(np.float64))
PY
log split exported
for a in resunet unet encdec; do
  grasp-studio trials --objects generated:50 --workers 2 --checkpoint checkpoints/$a.safetensors \
    --json > "$F/trials_generated_$a.json" 2>> "$F/errors.log"
  log trials $a done
done
grasp-studio trials --objects "$TEST_SPLIT" --n 250 --workers 2 --json \
  > "$F/trials_dataset_test.json" 2>> "$F/errors.log"
log trials dataset done
for knob in "noise 0.9" "density 0.5"; do
  set -- $knob
  grasp-studio trials --objects $DATA --split test --$1 $2 --workers 2 --json \
    > "$F/trials_test_$1${2/./}.json" 2>> "$F/errors.log"
done
grasp-studio trials --objects never_seen/held_back --workers 2 --json \
  > "$F/trials_never_seen_held_back.json" 2>> "$F/errors.log"
log trials split and never-seen done
grasp-studio trials --objects generated:50 --workers 2 --planner paper --json \
  > "$F/trials_generated_paper.json" 2>> "$F/errors.log"
log trials paper done
grasp-studio bench --json > "$F/bench.json" 2>> "$F/errors.log"
log bench done
python scripts/bench_networks.py --json --threads 2 --latency-grids 10 --repeats 2 \
  --step-repeats 2 --data $DATA > "$F/bench_networks.json" 2>> "$F/errors.log"
log bench_networks done
python scripts/measure_density.py --checkpoint checkpoints/resunet.safetensors --threads 2 --json \
  > "$F/density.json" 2>> "$F/errors.log"
log density done
grasp-studio sweep --objects generated:10 --density 1.0,0.9,0.8,0.7,0.6,0.5 --noise 0,0.3,0.6,0.9 --workers 2 \
  --out "$F/sweep" > "$F/sweep.txt" 2>> "$F/errors.log"
log sweep done
rm -rf "$TEST_SPLIT"
