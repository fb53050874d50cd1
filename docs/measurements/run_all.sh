#!/usr/bin/env bash
# Final measurements, sequential so that each has the two cores to itself.
set -u
cd /work/main
F=runs/final
DATA=../shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip
log() { echo "[$(date +%H:%M:%S)] $*" >> $F/progress.log; }
log start
for a in resunet unet encdec; do
  for s in train val test; do
    grasp-studio eval --checkpoint checkpoints/$a.safetensors --split $s --json > $F/eval_${a}_$s.json 2>> $F/errors.log
  done
done
grasp-studio eval --checkpoint checkpoints/resunet.safetensors --split test --precision fp32 --json > $F/eval_resunet_test_fp32.json 2>> $F/errors.log
log eval done
# The test-split models of the dataset, in the dataset layout: never seen in training.
python - <<'PY'
import numpy as np
from pathlib import Path
from grasp_studio.checkpoints import read_checkpoint_info
from grasp_studio.dataset import Split, load_dataset
info = read_checkpoint_info("checkpoints/resunet.safetensors")
data = load_dataset("../shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip")
test = data.subset(Split.from_dict(info.split).test)
out = Path("/tmp/ds_test/dataset"); out.mkdir(parents=True, exist_ok=True)
for c in test.category_names:
    m = np.asarray(test.categories) == c
    np.save(out / f"{c}_point_cloud_models.npy", test.occupancy[m].astype(np.float64))
    np.save(out / f"{c}_point_cloud_grasp_affordance.npy", test.graspable[m].astype(np.float64))
print(len(test))
PY
log split exported
/usr/bin/time -v -o $F/time_trials_generated.txt grasp-studio trials --objects generated:50 --workers 2 --json --out $F/trials_generated > $F/trials_generated.json 2>> $F/errors.log
log trials generated done
grasp-studio trials --objects /tmp/ds_test --n 250 --workers 2 --json --out $F/trials_dataset_test > $F/trials_dataset_test.json 2>> $F/errors.log
log trials dataset done
grasp-studio bench --json > $F/bench.json 2>> $F/errors.log
log bench done
grasp-studio trials --objects generated:50 --workers 2 --planner paper --json > $F/trials_generated_paper.json 2>> $F/errors.log
log trials paper done
