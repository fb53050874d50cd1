#!/usr/bin/env bash
set -u
cd /work/main
F=runs/final
log() { echo "[$(date +%H:%M:%S)] $*" >> $F/progress.log; }
while pgrep -f run_all.sh > /dev/null; do sleep 5; done
for a in unet encdec; do
  grasp-studio trials --objects generated:50 --workers 2 --checkpoint checkpoints/$a.safetensors --json > $F/trials_generated_$a.json 2>> $F/errors.log
  log trials $a done
done
grasp-studio sweep --objects generated:10 --density 1.0,0.9,0.8,0.7,0.6,0.5 --noise 0,0.3,0.6,0.9 --out $F/sweep > $F/sweep.txt 2>> $F/errors.log
log sweep done
python scripts/bench_training.py --json > $F/bench_training.json 2>> $F/errors.log
log bench_training done
