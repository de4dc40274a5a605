#!/usr/bin/env bash
# Lever of issue #21: the event head learns from the intended motion. head_closed_loop.py
# showed the demo's head ranks candidates by their shape, not by what the image shows (the
# same ranking for any view): odometry records the motion an obstacle lets through, and a
# contact's own future shows it (shortened steps head-on, sideways ones when sliding). Here
# the demo's world model is retrained from its resolved config (same data, pretrained
# encoder, 1300 steps, seed 0) with `--loss.event-sequence intended`: the head's own future is
# the motion before the contact carried on through it. Then the closed-loop diagnosis, and
# the planner (λ = 1) with and without the bumper reflex on the standard episodes, seeds 0
# and 1, against the demo's planner (contacts_reflex.sh has its rows).
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
P=${PYTHON:-.venv/bin/python}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/lever-intended}
[ -f $OUT/wm/model.safetensors ] || $L train wm --config $R/wm/config.yaml --train.out $OUT/wm --loss.event-sequence intended
[ -f $OUT/wm/eval_wm.json ] || $L eval wm --checkpoint $OUT/wm --dataset $R/data
[ -f $OUT/head_closed_loop.json ] || $P "$(dirname "$0")/head_closed_loop.py" --run $OUT/wm --episodes 40 --out $OUT/head_closed_loop.json
NAV="--episodes 100 --worlds 10 --max-steps 60 --image-size 64 --maps 0"
for seed in 0 1; do
  [ -f $OUT/seed$seed/nav.json ] || $L eval nav $NAV --seed $seed \
    --navigators "LWM planner (intended)=planner:$OUT/wm,LWM planner (intended) + reflex=reflex:planner:$OUT/wm" --out $OUT/seed$seed
done
