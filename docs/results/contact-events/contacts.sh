#!/usr/bin/env bash
# The runs behind docs/results/contact-events/README.md (issue #21), after `make demo` (or `lwmnav demo
# --out runs/demo`): the demo's own models, with the navigators the demo does not run, on
# the same 100 episodes (seed 0), a second draw (seed 1), and 200 episodes in 40 other held-out
# worlds (worlds 10-49, `--first-world 10`) that no choice was tuned on. One CPU job at a time.
# The steps are independent: `STEPS=13` or `STEPS=24` runs some of them (two single-thread
# processes, OMP_NUM_THREADS=1, use both cores of a 2-core machine).
set -euo pipefail
STEPS=${STEPS:-12345}
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/contacts}
need() { for run in "$@"; do [ -f "$run/summary.json" ] || { echo "missing $run: run the demo first" >&2; exit 1; }; done; }
need $R/wm
[[ $STEPS == 1 ]] || need $R/policy $R/policy-grpo $R/bc
mkdir -p $OUT
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
NAV="--image-size 64 --max-steps 60"
ALL="LWM planner=planner:$R/wm,LWM planner λ0=planner:$R/wm:contact_weight=0,LWM policy + GRPO=policy:$R/policy-grpo,BC=bc:$R/bc"

# 1. the demo's 100 episodes (seed 0): the planner rows the demo does not run (λ = 0 and 3; it needs only the world model)
[[ $STEPS != *1* ]] || [ -f $OUT/seed0-lambda/nav.json ] || { log "seed 0, λ 0 and 3"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 0 \
  --navigators "LWM planner λ0=planner:$R/wm:contact_weight=0,LWM planner λ3=planner:$R/wm:contact_weight=3" --out $OUT/seed0-lambda; }
# 4. the same episodes: the LWM policy before GRPO (what GRPO's contact-aware reward changed)
[[ $STEPS != *4* ]] || [ -f $OUT/seed0-policy/nav.json ] || { log "seed 0, policy before GRPO"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 0 \
  --navigators "LWM policy=policy:$R/policy" --out $OUT/seed0-policy; }
# 2. a second draw of the standard benchmark (seed 1), every learned navigator
[[ $STEPS != *2* ]] || [ -f $OUT/seed1/nav.json ] || { log "seed 1"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 1 --navigators "$ALL" --out $OUT/seed1; }
# 3. 200 episodes over 40 other held-out worlds (λ = 0 left out: its comparison is on 1 and 2)
[[ $STEPS != *3* ]] || [ -f $OUT/worlds10-49/nav.json ] || { log "worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 --seed 0 \
  --navigators "LWM planner=planner:$R/wm,LWM policy + GRPO=policy:$R/policy-grpo,BC=bc:$R/bc" --out $OUT/worlds10-49; }
# 5. route mode (subgoal images every 2 m along the shortest path) for the LWM planner, seed 0
[[ $STEPS != *5* ]] || [ -f $OUT/seed0-route/nav.json ] || { log "seed 0, route mode"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 0 \
  --subgoal-spacing-m 2 --navigators "LWM planner=planner:$R/wm" --out $OUT/seed0-route; }
log done
