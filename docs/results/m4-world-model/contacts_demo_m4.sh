#!/usr/bin/env bash
# The demo with the M = 4 world model, run at commit e76b5de where it was the demo's default
# (`lwmnav demo --out runs/demo-m4 --steps-only true`; today `--wm-preset
# configs/wm/tiny-p-m4.yaml --wm-steps 2900`; docs/results/m4-world-model/demo-m4/demo/), beyond its own nav stage (seed 0):
# seed 1 with and without the reflex (1), the 200 episodes of worlds 10-49 with it (2), and
# route mode (subgoals every 2 m) for the planner with it, seed 0 (3), and the LWM policy
# before GRPO with the reflex on seeds 0 and 1 and worlds 10-49 (4). `STEPS=13` runs some.
# The demo's world model is contacts_m4.sh's (runs/contacts/m4/wm) bit for bit (same seed and config), so the planner's
# worlds 10-49 row is contacts_m4.sh's and step 2 runs the two policies only.
set -euo pipefail
STEPS=${STEPS:-123}
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo-m4}
OUT=${OUT:-runs/contacts/demo-m4}
need() { for run in "$@"; do [ -f "$run/summary.json" ] || { echo "missing $run: run the demo first" >&2; exit 1; }; done; }
need $R/wm
[[ $STEPS != *[12]* ]] || need $R/policy-grpo $R/bc
[[ $STEPS != *4* ]] || need $R/policy
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
NAV="--image-size 64 --max-steps 60 --maps 0"
PLAIN="LWM planner=planner:$R/wm,LWM policy + GRPO=policy:$R/policy-grpo,BC=bc:$R/bc"
REFLEX="LWM planner + reflex=reflex:planner:$R/wm,LWM policy + GRPO + reflex=reflex:policy:$R/policy-grpo,BC + reflex=reflex:bc:$R/bc"
[[ $STEPS != *1* ]] || [ -f $OUT/seed1/nav.json ] || { log "seed 1"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 1 \
  --navigators "$PLAIN,$REFLEX" --out $OUT/seed1; }
[[ $STEPS != *2* ]] || [ -f $OUT/worlds10-49/nav.json ] || { log "worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 \
  --first-world 10 --seed 0 --navigators "${REFLEX#*,}" --out $OUT/worlds10-49; }
[[ $STEPS != *3* ]] || [ -f $OUT/seed0-route/nav.json ] || { log "seed 0, route mode"; $L eval nav $NAV --episodes 100 --worlds 10 \
  --seed 0 --subgoal-spacing-m 2 --navigators "LWM planner + reflex=reflex:planner:$R/wm" --out $OUT/seed0-route; }
PRE="LWM policy + reflex=reflex:policy:$R/policy"
for seed in 0 1; do
  [[ $STEPS != *4* ]] || [ -f $OUT/seed$seed-policy/nav.json ] || { log "seed $seed, policy before GRPO"; $L eval nav $NAV --episodes 100 \
    --worlds 10 --seed $seed --navigators "$PRE" --out $OUT/seed$seed-policy; }
done
[[ $STEPS != *4* ]] || [ -f $OUT/worlds10-49-policy/nav.json ] || { log "worlds 10-49, policy before GRPO"; $L eval nav $NAV --episodes 200 \
  --worlds 40 --first-world 10 --seed 0 --navigators "$PRE" --out $OUT/worlds10-49-policy; }
log done
