#!/usr/bin/env bash
# The LWM policy's run-to-run spread (issue #21, docs/results/contacts.md): does the M = 4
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
NAV="--image-size 64 --max-steps 60 --maps 0"
score() {  # score RUN NAME OUTDIR DATA
  local run=$1 name=$2 out=$3 data=$4
  [ -f $out/eval_policy.json ] || $L eval policy --checkpoint $run --dataset $data --seed 0 --out $out/eval_policy.json
  for seed in 0 1; do
    [ -f $out/seed$seed/nav.json ] || { log "$name seed $seed"; $L eval nav $NAV --episodes 100 --worlds 10 --seed $seed \
      --navigators "$name + reflex=reflex:policy:$run" --out $out/seed$seed; }
  done
  [ -f $out/worlds10-49/nav.json ] || { log "$name worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 \
    --seed 0 --navigators "$name + reflex=reflex:policy:$run" --out $out/worlds10-49; }
}
for tag in $TAGS; do
  R=${DEMO[$tag]}
  [ -f $R/policy/summary.json ] || { echo "missing $R/policy: run the demo first" >&2; exit 1; }
  mkdir -p $OUT/$tag-s0
  score $R/policy "LWM policy" $OUT/$tag-s0 $R/data
  for seed in $SEEDS; do
    run=$OUT/$tag-s$seed/policy
    [ -f $run/summary.json ] || { log "train $tag seed $seed"; $L train policy --config $R/policy/config.yaml \
      --train.seed $seed --train.out $run; }
    score $run "LWM policy" $OUT/$tag-s$seed $R/data
  done
done
log done
