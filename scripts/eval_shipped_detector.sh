#!/usr/bin/env bash
# Held-out evaluation of the shipped pedestrian detector: 16 simulated sequences x 40 frames (every 2nd scored), seeds 610-625
# (the 4 scenarios cycled; disjoint from training 500-539, validation 600-603 and every study/test seed).
# Usage: scripts/eval_shipped_detector.sh WORKDIR [CHECKPOINT]   (default checkpoint: sim-pedestrian)
set -euo pipefail
WORK=${1:?usage: $0 WORKDIR [CHECKPOINT]}
CKPT=${2:-sim-pedestrian}
PY=${PY:-.venv/bin/python}
SCEN=(crossing crowd long_occlusion robot_moving)
for i in $(seq 0 15); do
  [ -d "$WORK/heldout/training/velodyne/$(printf %04d $i)" ] && continue
  $PY -m reidmot.cli sim --scenario ${SCEN[$((i % 4))]} --frames 40 --seed $((610 + i)) --out "$WORK/heldout" \
      --seq $(printf %04d $i) --no-images --workers 1 --quiet > /dev/null
done
# every 2nd frame (0.2 s apart): 320 scans; all ground truth in range, and then only boxes with >= 5 LiDAR points
$PY -m reidmot.cli detect eval --data "$WORK/heldout" --checkpoint "$CKPT" --sequences 0000-0015 \
    --frames "$(seq -s, 0 2 38)" --bands 0,10,20,30,36 --min-points 0,5 --detector-backend torch --quiet \
    --json "$WORK/heldout_eval.json"
