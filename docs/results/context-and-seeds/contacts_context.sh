#!/usr/bin/env bash
# Past-frame context (issue #21, docs/results/context-and-seeds/README.md): the demo's world model
# (runs/demo/wm: tiny-p, 1 300 steps from runs/demo/encoder, seed 0) trained again with three
# past frames stacked after the observation (`model.context_frames 3`, 2 keyframes apart: NoMaD's
# 4 images), everything else the same (1); its planner with the bumper reflex on the standard
# episodes (seeds 0 and 1) and worlds 10-49 (2), and `eval wm` on the test split (3, both models). The same
# with the past frames' encoder weights started from the observation's (`model.context_init
# mean`) instead of zero (4, 5). The demo's LWM policy (runs/demo/policy: 2 000 steps on
# runs/demo/labels) trained again with three past frames (6), scored with the reflex (7). The
# two planners and the policy with their past views replaced by the current one, on the standard
# episodes (8).
# The demo's world model itself trained again with `train.seed` 1 and 2, no context, and its
# planners scored the same (9): the spread one training run's seed gives. The M = 4 world model
# of `contacts_m4.sh` (3 counterfactuals, 2 900 steps) with `train.seed 1`, scored the same (a):
# whether its gain over M = 16 outlasts a seed. `STEPS=12` runs some.
set -euo pipefail
STEPS=${STEPS:-123456789}
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/context}
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
NAV="--image-size 64 --max-steps 60 --maps 0"
train_context() {  # run flags...
  local run=$1; shift
  [ -f $run/summary.json ] || { log "train wm $*"; $L train wm --config $R/wm/config.yaml "$@" --train.out $run; }
}
score_planner() {  # run name out
  for seed in 0 1; do
    [ -f $3/seed$seed/nav.json ] || { log "$2, seed $seed"; $L eval nav $NAV --episodes 100 --worlds 10 --seed $seed \
      --navigators "$2=reflex:planner:$1" --out $3/seed$seed; }
  done
  [ -f $3/worlds10-49/nav.json ] || { log "$2, worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 \
    --seed 0 --navigators "$2=reflex:planner:$1" --out $3/worlds10-49; }
}
[[ $STEPS != *1* ]] || train_context $OUT/wm-k3 --model.context-frames 3
[[ $STEPS != *2* ]] || score_planner $OUT/wm-k3 "LWM planner k3 + reflex" $OUT/k3
for run in $OUT/wm-k3 $OUT/wm-k3-mean; do
  [[ $STEPS != *3* ]] || [ -f $run/eval_wm.json ] || [ ! -f $run/summary.json ] || $L eval wm --checkpoint $run --dataset $R/data --seed 0
done
[[ $STEPS != *4* ]] || train_context $OUT/wm-k3-mean --model.context-frames 3 --model.context-init mean
[[ $STEPS != *5* ]] || score_planner $OUT/wm-k3-mean "LWM planner k3 mean + reflex" $OUT/k3-mean
if [[ $STEPS == *6* ]]; then
  [ -f $OUT/policy-k3/summary.json ] || { log "train policy, context 3"; $L train policy --config $R/policy/config.yaml \
    --model.context-frames 3 --train.out $OUT/policy-k3; }
fi
source "$(dirname "$0")/../tools/score_policy_reflex.sh"
[[ $STEPS != *7* ]] || score_policy_reflex $OUT/policy-k3 "LWM policy k3" $OUT/policy-k3-nav $R/data
ablate() {  # spec name out
  for seed in 0 1; do
    [ -f $3/seed$seed/nav.json ] || { log "$2 ablation, seed $seed"; ${PYTHON:-.venv/bin/python} \
      "$(dirname "$0")/context_ablation.py" --spec $1 --name "$2" --seed $seed --out $3/seed$seed; }
  done
}
if [[ $STEPS == *8* ]]; then
  ablate reflex:planner:$OUT/wm-k3 "LWM planner k3 + reflex" $OUT/k3-ablation
  ablate reflex:planner:$OUT/wm-k3-mean "LWM planner k3 mean + reflex" $OUT/k3-mean-ablation
  ablate reflex:policy:$OUT/policy-k3 "LWM policy k3 + reflex" $OUT/policy-k3-ablation
fi
if [[ $STEPS == *9* ]]; then
  for seed in 1 2; do
    train_context $OUT/wm-seed$seed --train.seed $seed
    score_planner $OUT/wm-seed$seed "LWM planner seed $seed + reflex" $OUT/seed$seed-wm
  done
fi
if [[ $STEPS == *a* ]]; then
  train_context $OUT/wm-m4-seed1 --data.counterfactuals 3 --train.max-steps 2900 --train.seed 1
  score_planner $OUT/wm-m4-seed1 "LWM planner M4 seed 1 + reflex" $OUT/m4-seed1
fi
log done
