#!/usr/bin/env bash
# The learned planner's table (docs/results.md, "Learned grasp success"): every row for the
# planners named, each into OUT/ROW-PLANNER/ (trials.jsonl, summary.json), resumable.
# Usage: scripts/measure_planners.sh OUT "improved learned paper" [ROW ...]
set -euo pipefail
out=$1
planners=$2
shift 2
data=../shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip
vgn=../shared/data/vgn-objects
rows=("$@")
[ ${#rows[@]} -eq 0 ] && rows=(test250 never_seen density05 noise09 pile packed generated50)
declare -A args=(
  [test250]="--objects $data --split test --n 250"
  [never_seen]="--objects never_seen/held_back --trials-per-object 2"
  [density05]="--objects $data --split test --density 0.5"
  [noise09]="--objects $data --split test --noise 0.9"
  [pile]="--objects $vgn/pile/test --trials-per-object 2"
  [packed]="--objects $vgn/packed/test --trials-per-object 2"
  [generated50]="--objects generated:50"
)
for row in "${rows[@]}"; do
  for planner in $planners; do
    folder=$out/$row-$planner
    if [ -f "$folder/summary.json" ] && grep -q '"interrupted": false' "$folder/summary.json"; then
      continue
    fi
    resume=""
    [ -f "$folder/trials.jsonl" ] && resume="--resume"
    # shellcheck disable=SC2086
    python -m grasp_studio trials ${args[$row]} --planner "$planner" --workers 1 \
      --out "$folder" $resume --json > /dev/null
    echo "$row $planner: $(python -c "import json,sys; print(json.load(open(sys.argv[1]))['success_rate'])" "$folder/summary.json")"
  done
done
