#!/usr/bin/env bash
# Past-frame context (issue #21, docs/results/contacts.md): the demo's world model
# (runs/demo/wm: tiny-p, 1 300 steps from runs/demo/encoder, seed 0) trained again with three
# past frames stacked after the observation (`model.context_frames 3`, 2 keyframes apart: NoMaD's
# 4 images), everything else the same (1); its planner with the bumper reflex on the standard
# episodes (seeds 0 and 1) and worlds 10-49 (2), and `eval wm` on the test split (3). The same
# with one past frame (4, 5). `STEPS=12` runs some.
set -euo pipefail
STEPS=${STEPS:-12345}
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/context}
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
NAV="--image-size 64 --max-steps 60 --maps 0"
train_context() {  # frames run
  [ -f $2/summary.json ] || { log "train wm, context $1"; $L train wm --config $R/wm/config.yaml --model.context-frames $1 \
    --train.out $2; }
}
score_planner() {  # run name out
  for seed in 0 1; do
    [ -f $3/seed$seed/nav.json ] || { log "$2, seed $seed"; $L eval nav $NAV --episodes 100 --worlds 10 --seed $seed \
      --navigators "$2=reflex:planner:$1" --out $3/seed$seed; }
  done
  [ -f $3/worlds10-49/nav.json ] || { log "$2, worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 \
    --seed 0 --navigators "$2=reflex:planner:$1" --out $3/worlds10-49; }
}
[[ $STEPS != *1* ]] || train_context 3 $OUT/wm-k3
[[ $STEPS != *2* ]] || score_planner $OUT/wm-k3 "LWM planner k3 + reflex" $OUT/k3
[[ $STEPS != *3* ]] || [ -f $OUT/wm-k3/eval_wm.json ] || $L eval wm --checkpoint $OUT/wm-k3 --dataset $R/data --seed 0
[[ $STEPS != *4* ]] || train_context 1 $OUT/wm-k1
[[ $STEPS != *5* ]] || score_planner $OUT/wm-k1 "LWM planner k1 + reflex" $OUT/k1
log done
