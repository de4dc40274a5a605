#!/usr/bin/env bash
# Arrival rules on the navigator's own states: `lwmnav calibrate arrival --on episodes` against
# the test split's pairs (`--on pairs`, what every earlier result used), in closed loop.
#   per world model: a copy of its run folder (its pairs rule kept beside it as arrival-pairs.json),
#   the closed-loop calibration (200 watched rollouts of `reflex:planner:COPY` in training worlds
#   0-9, episode seed 1), then the benchmark's row `LWM planner + reflex` on the demo's 200
#   episodes (held-out worlds 0-9, episode seed 0), as closed_loop.sh of the correlation study ran
#   it with the pairs rule.
# World models: the study's correlation-soft seeds 0-2 (runs/loc, their pairs-rule rows are
# runs/loc/nav-correlation-soft-sN), and the demo's own (runs/demo-soft/wm, the shipped sim-lwm).
# BC: the demo's (runs/demo-soft/bc), `reflex:bc`.
# One process at a time (each stage's own 2 workers); a finished step is skipped, so it resumes.
set -euo pipefail
OUT=${OUT:-runs/arrival}
SEEDS=${SEEDS:-0 1 2}
MODELS=${MODELS:-demo-wm demo-bc}
EPISODES=${EPISODES:-200}
WORKERS=${WORKERS:-2}
mkdir -p "$OUT"
source "$(dirname "$0")/../correlation/timed.sh"

copy_run() {  # copy_run SRC DST: the run folder without its checkpoints (the models and the pairs rule)
  [ -d "$2" ] && return 0
  mkdir -p "$2.tmp"
  find "$1" -maxdepth 1 -type f -exec cp {} "$2.tmp/" \;
  cp "$2.tmp/arrival.json" "$2.tmp/arrival-pairs.json"
  mv "$2.tmp" "$2"
}

arm() {  # arm NAME SRC KIND: calibrate a copy of SRC on episodes, then the benchmark's row
  local name=$1 src=$2 kind=$3 run="$OUT/$1"
  copy_run "$src" "$run"
  if ! grep -q '"source": "episodes"' "$run/arrival.json"; then
    timed "calibrate $name on episodes" lwmnav calibrate arrival --run "$run" --on episodes --rollouts.workers "$WORKERS" --rollouts.progress false
  fi
  [ -f "$OUT/nav-$name/nav.json" ] || timed "nav $name ($EPISODES episodes)" \
    lwmnav eval nav --navigators "$kind + reflex ($name episodes rule)=reflex:$(echo "$kind" | sed 's/LWM planner/planner/;s/BC/bc/'):$run" \
      --episodes.count "$EPISODES" --episodes.seed 0 --worlds 10 --success.max-steps 80 --maps 0 \
      --workers "$WORKERS" --progress false --out "$OUT/nav-$name"
}

for model in $MODELS; do
  case $model in
    demo-wm) arm demo-wm runs/demo-soft/wm "LWM planner" ;;
    demo-bc) arm demo-bc runs/demo-soft/bc "BC" ;;
    soft) for seed in $SEEDS; do arm "soft-s$seed" "runs/loc/wm-correlation-soft-s$seed" "LWM planner"; done ;;
    *) echo "unknown model $model" >&2; exit 2 ;;
  esac
done
