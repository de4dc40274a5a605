#!/usr/bin/env bash
# Issue #37's closed-loop states lever: the correlation-soft encoder's pose pretraining (3 000
# steps, the demo's) with a quarter of its pairs drawn from states the demo's planner visited in
# training worlds, each with its goal image and the goal's true pose; then the demo's world
# model on it, scored offline (demo test samples, held-out worlds) and in closed loop (the
# demo's 200 benchmark episodes in held-out worlds 0-9).
#   1. rollouts: the demo's planner with the bumper reflex, its arrival watched but never obeyed
#      (`:arrival=watch`, so a rollout runs its 80 steps and lingers where it reaches), 320
#      episodes of episode seed 1 in the 32 training worlds (the demo dataset's);
#   2. `lwmnav data closed-loop`: every visited state within 3.5 m of its goal, as a pose pair;
#   3. the correlation study's run.sh, arm correlation-soft-closed-loop (--data.closed-loop-share 0.25),
#      then its closed_loop.sh.
# Each step is skipped when its output exists, so the script resumes.
set -euo pipefail
DEMO=${DEMO:-runs/demo-long}
OUT=${OUT:-runs/loc-cl}
PAIRS=${PAIRS:-runs/closed-loop/pairs}
ROLLOUTS=${ROLLOUTS:-runs/closed-loop/rollouts}
SEEDS=${SEEDS:-0 1 2}
here=$(dirname "$0")
[ -f "$ROLLOUTS/nav.json" ] || lwmnav eval nav --navigators "watched=reflex:planner:$DEMO/wm:arrival=watch" \
  --held-out false --worlds 32 --episodes.count 320 --episodes.seed 1 --success.max-steps 80 --maps 0 --workers 2 \
  --progress false --out "$ROLLOUTS"
[ -f "$PAIRS/pairs.json" ] || lwmnav data closed-loop --nav "$ROLLOUTS/nav.json" --out "$PAIRS" --progress false
CLOSED_LOOP=$PAIRS STAGES="encoder wm" ARMS=correlation-soft-closed-loop SEEDS="$SEEDS" OUT=$OUT ENCODER_STEPS=3000 \
  bash "$here/../correlation/run.sh"
ARMS=correlation-soft-closed-loop SEEDS="$SEEDS" OUT=$OUT bash "$here/../correlation/closed_loop.sh"
