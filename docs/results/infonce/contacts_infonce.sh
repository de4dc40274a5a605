#!/usr/bin/env bash
# Lever of issue #21: the compatibility loss. The demo's world model retrained with InfoNCE
# instead of MSE-log (docs/results/ablation/README.md: InfoNCE 67-68 % ACC3 against 57 % at 800 steps), everything
# else as the demo's run (its resolved config: same data, pretrained encoder, event head,
# 1300 steps, seed 0), then planned on the standard benchmark, seeds 0 and 1, against the
# demo's MSE-log planner on the same episodes.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/lever-infonce}
[ -f $OUT/wm/model.safetensors ] || $L train wm --config $R/wm/config.yaml --train.out $OUT/wm --loss.kind infonce
[ -f $OUT/wm/eval_wm.json ] || $L eval wm --checkpoint $OUT/wm --dataset $R/data
NAV="--episodes 100 --worlds 10 --max-steps 60 --image-size 64 --maps 0"
[ -f $OUT/seed0/nav.json ] || $L eval nav $NAV --seed 0 --navigators "LWM planner (InfoNCE)=planner:$OUT/wm" --out $OUT/seed0
[ -f $OUT/seed1/nav.json ] || $L eval nav $NAV --seed 1 \
  --navigators "LWM planner (InfoNCE)=planner:$OUT/wm,LWM planner (MSE-log)=planner:$R/wm" --out $OUT/seed1
