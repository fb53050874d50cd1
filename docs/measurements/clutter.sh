#!/bin/bash
# The clutter figures of docs/results.md: one run after another, one worker each (resumable:
# run it again, or with larger counts, and finished rounds are kept).
# Usage: bash docs/measurements/clutter.sh OUT [SCENES] [COMPARE_SCENES]
# ONLY=name[,name...] runs only those rows (e.g. ONLY=pile-learned-clusters,packed-learned-clusters).
set -u
OUT=${1:?usage: docs/measurements/clutter.sh OUT [SCENES] [COMPARE_SCENES]}
N=${2:-30}
M=${3:-15}
V=../shared/data/vgn-objects
DATA=../shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip
run() {
    n=$1; name=$2; shift 2
    if [ -n "${ONLY:-}" ] && [[ ",$ONLY," != *",$name,"* ]]; then return; fi
    python -m grasp_studio clutter --scenes "$n" --out "$OUT/$name" --resume --json "$@" \
        > "$OUT/$name.json" || echo "failed: $name" >&2
}
mkdir -p "$OUT"
run "$N" pile-improved-clusters   --objects $V/pile/test --layout pile
run "$N" packed-improved-clusters --objects $V/packed/test --layout packed
run "$M" pile-paper-clusters      --objects $V/pile/test --layout pile --planner paper
run "$M" packed-paper-clusters    --objects $V/packed/test --layout packed --planner paper
run "$M" pile-improved-true       --objects $V/pile/test --layout pile --segmentation true
run "$M" packed-improved-true     --objects $V/packed/test --layout packed --segmentation true
run "$M" pile-learned-clusters    --objects $V/pile/test --layout pile --planner learned
run "$M" packed-learned-clusters  --objects $V/packed/test --layout packed --planner learned
run 5 pile10-improved-clusters    --objects $V/pile/test --layout pile --objects-per-scene 10
run 5 dataset-test-pile           --objects $DATA --split test --layout pile
