#!/usr/bin/env bash
# The LWM policy's run-to-run spread (issue #21, docs/results/policy-seeds/README.md): does the M = 4
# demo's policy navigate worse than the M = 16 demo's because of its labels, or is it one
# training run's luck? The demo's own policy stage (config.yaml of RUN/policy) is trained again
# with train.seed 1 and 2 on each demo's labels (runs/demo: M = 16; runs/demo-m4: M = 4), and
# every policy (seed 0 is the demo's own) is scored offline (`eval policy`) and with the
# reflex before GRPO on the standard episodes (seeds 0 and 1) and on worlds 10-49.
# `SEEDS="1"` and `TAGS="m16"` run some.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
OUT=${OUT:-runs/policy-seeds}
SEEDS=${SEEDS:-1 2}
TAGS=${TAGS:-m16 m4}
declare -A DEMO=([m16]=runs/demo [m4]=runs/demo-m4)
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
source "$(dirname "$0")/../tools/score_policy_reflex.sh"
for tag in $TAGS; do
  R=${DEMO[$tag]}
  [ -f $R/policy/summary.json ] || { echo "missing $R/policy: run the demo first" >&2; exit 1; }
  mkdir -p $OUT/$tag-s0
  score_policy_reflex $R/policy "LWM policy" $OUT/$tag-s0 $R/data
  for seed in $SEEDS; do
    run=$OUT/$tag-s$seed/policy
    [ -f $run/summary.json ] || { log "train $tag seed $seed"; $L train policy --config $R/policy/config.yaml \
      --train.seed $seed --train.out $run; }
    score_policy_reflex $run "LWM policy" $OUT/$tag-s$seed $R/data
  done
done
log done
