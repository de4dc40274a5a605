#!/usr/bin/env bash
# Issue #37, first lever of item 2 (a pilot): later fusion (goal_prompting cross_view, the
# observation tokens attending to the goal's through 2 cross-view blocks) against the demo's
# early fusion, both from scratch, the same 400 steps of the tiny-p preset, seeds 0-2, on the
# demo's dataset; eval wm on the demo's 520 test samples. Arms interleaved, one process at a time.
set -euo pipefail
DATA=${DATA:-runs/demo/data}
OUT=${OUT:-runs/fusion-pilot}
STEPS=${STEPS:-400}
for seed in 0 1 2; do
  for arm in early_fusion cross_view; do
    run="$OUT/$arm-s$seed"
    if [ ! -f "$run/eval_wm.json" ]; then
      start=$(date +%s)
      lwmnav train wm --config configs/wm/tiny-p.yaml --data.dataset "$DATA" --model.goal-prompting "$arm" \
        --train.out "$run" --train.seed "$seed" --train.max-steps "$STEPS" --train.max-minutes 0
      lwmnav eval wm --checkpoint "$run" --dataset "$DATA"
      echo "$arm seed $seed: $(( $(date +%s) - start )) s" | tee -a "$OUT/wall.txt"
    fi
  done
done
