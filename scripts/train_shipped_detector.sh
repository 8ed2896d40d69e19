#!/usr/bin/env bash
# Train the shipped pedestrian PointPillars (src/reidmot/detection/weights/) on simulated LiDAR.
# Seeds are disjoint from every study/test seed (study test 100-109, study training 200-202,
# validation 300+): training 500-539, validation during training 600-603, held-out evaluation 610-625
# (scripts/eval_shipped_detector.sh).
# Usage: scripts/train_shipped_detector.sh WORKDIR   (then scripts/ship_detector.py writes the package file)
set -euo pipefail
WORK=${1:?usage: $0 WORKDIR}
PY=${PY:-.venv/bin/python}
SCEN=(crossing crowd long_occlusion robot_moving)
mkdir -p "$WORK"
for i in $(seq 0 39); do   # training: 40 sequences x 40 frames, seeds 500-539, the 4 scenarios cycled
  [ -f "$WORK/sim/training/velodyne/$(printf %04d $i)/000039.bin" ] && continue   # (a rerun keeps finished ones)
  $PY -m reidmot.cli sim --scenario ${SCEN[$((i % 4))]} --frames 40 --seed $((500 + i)) --out "$WORK/sim" \
      --seq $(printf %04d $i) --no-images --workers 1 --quiet > /dev/null
done
for i in $(seq 0 3); do    # validation during training: seeds 600-603
  [ -f "$WORK/sim/training/velodyne/$(printf %04d $((100 + i)))/000039.bin" ] && continue
  $PY -m reidmot.cli sim --scenario ${SCEN[$((i % 4))]} --frames 40 --seed $((600 + i)) --out "$WORK/sim" \
      --seq $(printf %04d $((100 + i))) --no-images --workers 1 --quiet > /dev/null
done
echo "simulated $(date -u +%H:%M:%S)"
# every 4th frame (0.4 s apart): 400 training scans, 40 validation scans; 12 epochs x 100 iterations (batch 4)
$PY -m reidmot.cli detect train --data "$WORK/sim" --out "$WORK/train" --model small --x-max 35.84 --y-half 15.36 \
    --layers 1,1,1 --filters 32,32,64 --upsample-filters 32,32,32 --sequences 0000-0039 \
    --frames 0,4,8,12,16,20,24,28,32,36 --val-sequences 0100-0103 --val-frames 0,4,8,12,16,20,24,28,32,36 \
    --epochs 12 --batch-size 4 --threads 1 --seed 0 --no-resume --quiet
echo "trained $(date -u +%H:%M:%S)"
