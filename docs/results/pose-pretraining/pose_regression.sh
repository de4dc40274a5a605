#!/usr/bin/env bash
# The encoder alone in closed loop (issue #21, docs/results/pose-pretraining/README.md): the demo's
# pose-pretrained encoder (runs/demo/encoder, 1 100 steps) as a navigator (`policy:ENCODER_RUN`
# drives the straight line to its goal-pose estimate) with the bumper reflex, on the standard
# episodes (seeds 0 and 1) and worlds 10-49 (1); the same encoder pretraining run twice as long
# (2 200 steps, the demo's config otherwise) and scored the same (2); the demo's pretraining with
# half its pairs across trajectories (`data.cross_trajectory 0.5`: the second frame another
# trajectory's keyframe within 3 m in the same world), scored the same (3); the same with a fifth
# of the pairs across trajectories (4). `STEPS=1` runs some.
set -euo pipefail
STEPS=${STEPS:-1234}
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/contacts/pose}
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
source "$(dirname "$0")/../tools/score_policy_reflex.sh"
[[ $STEPS != *1* ]] || score_policy_reflex $R/encoder "pose regression" $OUT/demo $R/data
if [[ $STEPS == *2* ]]; then
  run=$OUT/encoder-2200
  [ -f $run/summary.json ] || { log "pretrain 2 200 steps"; $L train encoder --config $R/encoder/config.yaml \
    --train.max-steps 2200 --train.max-minutes 0 --train.out $run; }
  score_policy_reflex $run "pose regression 2200" $OUT/steps2200 $R/data
fi
if [[ $STEPS == *3* ]]; then
  run=$OUT/encoder-cross
  [ -f $run/summary.json ] || { log "pretrain with cross-trajectory pairs"; $L train encoder --config $R/encoder/config.yaml \
    --data.cross-trajectory 0.5 --train.out $run; }
  score_policy_reflex $run "pose regression cross" $OUT/cross $R/data
fi
if [[ $STEPS == *4* ]]; then
  run=$OUT/encoder-cross20
  [ -f $run/summary.json ] || { log "pretrain with a fifth of the pairs across trajectories"; $L train encoder \
    --config $R/encoder/config.yaml --data.cross-trajectory 0.2 --train.out $run; }
  score_policy_reflex $run "pose regression cross 0.2" $OUT/cross20 $R/data
fi
log done
