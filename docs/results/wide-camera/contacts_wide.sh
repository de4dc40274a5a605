#!/usr/bin/env bash
# The wide camera (issue #21): the whole demo with configs/sim/wide.yaml (120° instead of
# 90°; `lwmnav demo --out runs/demo-wide --sim-preset configs/sim/wide.yaml --steps-only true`,
# its own data, models and seed-0 benchmark through the 120° camera), then seed 1 and the
# bumper reflex on seed 0, seed 1 and worlds 10-49, to set against the 90° demo's rows on the
# same episodes (contacts_reflex.sh). Views must match the training camera: --fov-deg 120.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
R=${WIDE:-runs/demo-wide}
OUT=${OUT:-runs/contacts/wide}
NAV="--image-size 64 --max-steps 60 --fov-deg 120 --maps 0"
STD="--episodes 100 --worlds 10"
[ -f $OUT/seed1/nav.json ] || $L eval nav $NAV $STD --seed 1 --out $OUT/seed1 \
  --navigators "LWM policy + GRPO=policy:$R/policy-grpo,LWM planner=planner:$R/wm,BC=bc:$R/bc"
[ -f $OUT/seed0-reflex/nav.json ] || $L eval nav $NAV $STD --seed 0 --out $OUT/seed0-reflex \
  --navigators "LWM policy + GRPO + reflex=reflex:policy:$R/policy-grpo,LWM planner + reflex=reflex:planner:$R/wm,BC + reflex=reflex:bc:$R/bc"
REFLEX="LWM policy + GRPO + reflex=reflex:policy:$R/policy-grpo,LWM planner + reflex=reflex:planner:$R/wm,BC + reflex=reflex:bc:$R/bc"
[ -f $OUT/seed1-reflex/nav.json ] || $L eval nav $NAV $STD --seed 1 --out $OUT/seed1-reflex --navigators "$REFLEX"
[ -f $OUT/worlds10-49-reflex/nav.json ] || $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 --seed 0 \
  --out $OUT/worlds10-49-reflex --navigators "$REFLEX"
