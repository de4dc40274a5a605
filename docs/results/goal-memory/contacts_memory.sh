#!/usr/bin/env bash
# The goal memory (issue #21, docs/results/goal-memory/README.md): the demo's planner (runs/demo/wm,
# `lwmnav demo --out runs/demo --steps-only true`) with the reflex and the goal remembered by
# wheel odometry (`reflex:memory:planner:…`, default odometry noise 0.05), on the standard
# episodes (seeds 0 and 1) and on worlds 10-49 (1-3); with exact odometry and with 4× the
# noise, seed 0 (4); route mode, seed 0 (5); the M = 4 world model (contacts_m4.sh's
# runs/contacts/m4/wm), seeds 0 and 1 and worlds 10-49 (6). Each is against the reflex
# rows without the memory already in docs/results/bumper-reflex/reflex/ and
# docs/results/m4-world-model/m4/. `STEPS=12` runs some.
set -euo pipefail
STEPS=${STEPS:-123456}
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
M4=${M4:-runs/contacts/m4/wm}
OUT=${OUT:-runs/contacts/memory}
[ -f $R/wm/summary.json ] || { echo "missing $R/wm: run the demo first" >&2; exit 1; }
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
NAV="--image-size 64 --max-steps 60 --maps 0"
MEM="LWM planner + memory + reflex=reflex:memory:planner:$R/wm"
run() {  # run STEP FOLDER LOG-LINE ARGS…
  local step=$1 folder=$2 what=$3; shift 3
  [[ $STEPS != *$step* ]] || [ -f $OUT/$folder/nav.json ] || { log "$what"; $L eval nav $NAV "$@" --out $OUT/$folder; }
}
run 1 seed0 "seed 0" --episodes 100 --worlds 10 --seed 0 --navigators "$MEM"
run 2 seed1 "seed 1" --episodes 100 --worlds 10 --seed 1 --navigators "$MEM"
run 3 worlds10-49 "worlds 10-49" --episodes 200 --worlds 40 --first-world 10 --seed 0 --navigators "$MEM"
run 4 seed0-exact "seed 0, exact odometry" --episodes 100 --worlds 10 --seed 0 --odometry-noise 0 --navigators "$MEM"
run 4 seed0-noise20 "seed 0, odometry noise 0.2" --episodes 100 --worlds 10 --seed 0 --odometry-noise 0.2 --navigators "$MEM"
run 5 seed0-route "seed 0, route mode" --episodes 100 --worlds 10 --seed 0 --subgoal-spacing-m 2 --navigators "$MEM"
if [[ $STEPS == *6* ]]; then
  [ -f $M4/summary.json ] || { echo "missing $M4: run contacts_m4.sh first" >&2; exit 1; }
  MEM4="LWM planner M4 + memory + reflex=reflex:memory:planner:$M4"
  run 6 m4-seed0 "M = 4, seed 0" --episodes 100 --worlds 10 --seed 0 --navigators "$MEM4"
  run 6 m4-seed1 "M = 4, seed 1" --episodes 100 --worlds 10 --seed 1 --navigators "$MEM4"
  run 6 m4-worlds10-49 "M = 4, worlds 10-49" --episodes 200 --worlds 40 --first-world 10 --seed 0 --navigators "$MEM4"
fi
log done
