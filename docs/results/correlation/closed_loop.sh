#!/usr/bin/env bash
# Issue #37 item 2, in closed loop: the world models of run.sh's arms as the demo's planner row
# (`LWM planner + reflex`) under the benchmark's rules, on the demo's episodes (200 episodes of
# held-out worlds 0-9, episode seed 0, STOP within 1 m, no sliding, 80 steps).
#   per arm and seed: `lwmnav calibrate arrival` on the demo's test pairs (the demo's rule for its
#   planner), then one `lwmnav eval nav` with that row alone.
# One process at a time (eval nav's own 2 workers); a finished row (its nav.json present) is
# skipped, so the script resumes.
set -euo pipefail
DATA=${DATA:-runs/demo/data}
OUT=${OUT:-runs/loc}
SEEDS=${SEEDS:-0 1 2}
ARMS=${ARMS:-conv correlation}
EPISODES=${EPISODES:-200}
WORKERS=${WORKERS:-2}

source "$(dirname "$0")/timed.sh"

for seed in $SEEDS; do
  for arm in $ARMS; do
    wm="$OUT/wm-$arm-s$seed"
    [ -f "$wm/arrival.json" ] || lwmnav calibrate arrival --run "$wm" --dataset "$DATA" --seed 0
    nav="$OUT/nav-$arm-s$seed"
    [ -f "$nav/nav.json" ] || timed "nav $arm seed $seed ($EPISODES episodes)" \
      lwmnav eval nav --navigators "LWM planner + reflex ($arm s$seed)=reflex:planner:$wm" \
        --episodes.count "$EPISODES" --episodes.seed 0 --worlds 10 --success.max-steps 80 --maps 0 \
        --workers "$WORKERS" --progress false --out "$nav"
  done
done
