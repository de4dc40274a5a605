#!/usr/bin/env bash
# The bumper reflex (issue #21, docs/results/bumper-reflex/README.md): the demo's own models (runs/demo,
# `lwmnav demo --out runs/demo --steps-only true`) with and without `reflex:` on the standard
# episodes (seeds 0 and 1) and on 200 episodes in 40 other held-out worlds (10-49). The plain
# rows of worlds 10-49 are in the same run; seed 0's plain planner checks that the
# demo's own nav stage (docs/results/topomap/demo-bf3261c/nav) is reproduced; step 4 is seed 1 without it,
# step 5 route mode, step 6 the LWM policy before GRPO.
# `STEPS=12` runs some of the steps.
set -euo pipefail
STEPS=${STEPS:-123456}
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/contacts/reflex}
for run in $R/wm $R/policy-grpo $R/bc; do [ -f "$run/summary.json" ] || { echo "missing $run: run the demo first" >&2; exit 1; }; done
mkdir -p $OUT
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
NAV="--image-size 64 --max-steps 60"
REFLEX="LWM planner + reflex=reflex:planner:$R/wm,LWM policy + GRPO + reflex=reflex:policy:$R/policy-grpo,BC + reflex=reflex:bc:$R/bc"
PLAIN="LWM planner=planner:$R/wm,LWM policy + GRPO=policy:$R/policy-grpo,BC=bc:$R/bc"
[[ $STEPS != *1* ]] || [ -f $OUT/seed0/nav.json ] || { log "seed 0"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 0 \
  --navigators "LWM planner=planner:$R/wm,$REFLEX" --out $OUT/seed0; }
[[ $STEPS != *2* ]] || [ -f $OUT/seed1/nav.json ] || { log "seed 1"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 1 \
  --navigators "$REFLEX" --out $OUT/seed1; }
[[ $STEPS != *3* ]] || [ -f $OUT/worlds10-49/nav.json ] || { log "worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 --seed 0 \
  --navigators "$PLAIN,$REFLEX" --out $OUT/worlds10-49; }
# 4. seed 1 without the reflex
[[ $STEPS != *4* ]] || [ -f $OUT/seed1-plain/nav.json ] || { log "seed 1, no reflex"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 1 \
  --navigators "$PLAIN" --out $OUT/seed1-plain; }
# 5. route mode (subgoal images every 2 m along the shortest path), the planner with and without the reflex, seed 0
[[ $STEPS != *5* ]] || [ -f $OUT/seed0-route/nav.json ] || { log "seed 0, route mode"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 0 \
  --subgoal-spacing-m 2 --maps 0 --navigators "LWM planner=planner:$R/wm,LWM planner + reflex=reflex:planner:$R/wm" --out $OUT/seed0-route; }
# 6. the LWM policy before GRPO, with and without the reflex (what GRPO adds), seeds 0 and 1
for seed in 0 1; do
  [[ $STEPS != *6* ]] || [ -f $OUT/seed$seed-policy/nav.json ] || { log "seed $seed, policy before GRPO"; $L eval nav $NAV --episodes 100 --worlds 10 \
    --seed $seed --maps 0 --navigators "LWM policy=policy:$R/policy,LWM policy + reflex=reflex:policy:$R/policy" --out $OUT/seed$seed-policy; }
done
log done
