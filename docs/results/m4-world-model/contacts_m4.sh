#!/usr/bin/env bash
# Lever of issue #21: fewer counterfactuals, more steps, in the same world-model wall time
# (docs/results/m4-world-model/README.md). docs/results/ablation/README.md's Table 3 has M = 4 as good as M = 16 at equal steps
# (PE 0.826 against 0.823 m at 800 steps) for 0.44x the time per step. Here the demo's world
# model is retrained from its resolved config with M = 4 (`--data.counterfactuals 3`) for
# 2 900 steps instead of 1 300 (about the same wall time), seed 0; then eval wm and the planner
# with the reflex on the standard episodes (seeds 0 and 1) and on worlds 10-49.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/contacts/m4}
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
[ -f $OUT/wm/model.safetensors ] || { log "world model"; $L train wm --config $R/wm/config.yaml --data.counterfactuals 3 \
  --train.max-steps 2900 --train.out $OUT/wm; }
[ -f $OUT/wm/eval_wm.json ] || { log "eval wm"; $L eval wm --checkpoint $OUT/wm --dataset $R/data; }
NAV="--image-size 64 --max-steps 60 --maps 0"
NAVS="LWM planner (M 4) + reflex=reflex:planner:$OUT/wm"
for seed in 0 1; do
  [ -f $OUT/seed$seed/nav.json ] || { log "seed $seed"; $L eval nav $NAV --episodes 100 --worlds 10 --seed $seed --navigators "$NAVS" --out $OUT/seed$seed; }
done
[ -f $OUT/worlds10-49/nav.json ] || { log "worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 --seed 0 \
  --navigators "$NAVS" --out $OUT/worlds10-49; }
log done
