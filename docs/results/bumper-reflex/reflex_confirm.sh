#!/usr/bin/env bash
# The reflex's escape angle: reflex_sweep.py found 90° (along the touching sector's tangent)
# best for the planner on seed 0 (56 % against 47 % at 110°). Checked on episodes it was not
# chosen on: seed 1 for every learned navigator, and the 200 episodes of worlds 10-49 for the
# planner, against the 110° rows of contacts_reflex.sh on the same episodes.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/contacts/reflex90}
NAV="--image-size 64 --max-steps 60 --maps 0"
[ -f $OUT/seed1/nav.json ] || $L eval nav $NAV --episodes 100 --worlds 10 --seed 1 --out $OUT/seed1 --navigators \
  "LWM planner + reflex 90°=reflex:escape_deg=90:planner:$R/wm,LWM policy + GRPO + reflex 90°=reflex:escape_deg=90:policy:$R/policy-grpo,BC + reflex 90°=reflex:escape_deg=90:bc:$R/bc"
[ -f $OUT/worlds10-49/nav.json ] || $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 --seed 0 --out $OUT/worlds10-49 \
  --navigators "LWM planner + reflex 90°=reflex:escape_deg=90:planner:$R/wm"
