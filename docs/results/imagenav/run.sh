#!/usr/bin/env bash
# The image-goal benchmark study (issue #34): the demo's models under the benchmark's rules
# (STOP within 1 m, no sliding, strata 1.5-3 / 3-5 / 5-10 m, 80 steps), on 200 episodes of the
# standard held-out worlds and 200 of worlds 10-49, every row beside the vision-free floor
# and the no-vision ablations.
#
#   RUN=runs/demo bash docs/results/imagenav/run.sh        # after `lwmnav demo --steps-only`
#
# The demo's own nav stage is the standard set's main rows (200 episodes, seed 0, the same
# episodes); this script adds the rows without the reflex there, and runs every row on
# worlds 10-49. Each `eval nav` runs over two worker processes (one torch thread each);
# tables.py joins the standard set's two runs and writes benchmark.md.
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:-runs/demo}
OUT=${OUT:-docs/results/imagenav}
LWMNAV=${LWMNAV:-.venv/bin/lwmnav}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
WM=$RUN/wm; GRPO=$RUN/policy-grpo; BC=$RUN/bc
# the demo's camera (configs/sim/default.yaml): 64 px, 0.5 m high, 90°
COMMON=(--image-size 64 --camera-height-m 0.5 --fov-deg 90 --robot-radius-m 0.25 --episodes 200 --seed 0 --maps 0
        --progress false --workers 2 --floor "blind + reflex")
EXTRA="LWM planner=planner:$WM,LWM policy + GRPO=policy:$GRPO,BC=bc:$BC,blind=ahead:stop_m=median"
# a lever on early STOPs: the planner's rule must hold for two answers in a row
EXTRA+=",LWM planner + reflex (STOP 2 in a row)=reflex:planner:$WM:consecutive=2"
# worlds 10-49: the key rows against the floor (the ablations and the rows without the
# reflex are measured on the standard set only: the session's CPU did not stretch further)
ROWS="LWM planner + reflex=reflex:planner:$WM,LWM policy + GRPO + reflex=reflex:policy:$GRPO,BC + reflex=reflex:bc:$BC"
ROWS+=",blind + reflex=reflex:ahead:stop_m=median"

run_set() {  # name, rows, extra flags...
  local name=$1 rows=$2; shift 2
  local started=$SECONDS
  "$LWMNAV" eval nav "${COMMON[@]}" "$@" --navigators "$rows" --out "$OUT/$name" > "$OUT/$name.log" 2>&1
  echo "$name: $((SECONDS - started)) s" | tee -a "$OUT/wall_times.txt"
}

run_set standard-extra "$EXTRA" --worlds 10     # beside $RUN/nav/nav.json, the demo's
run_set worlds10-49 "$ROWS" --worlds 40 --first-world 10
# a lever on early STOPs: the planner's threshold calibrated to 97 % precision on the test
# pairs instead of 90 % (a copy of the world-model run folder with its own arrival.json)
STRICT=$RUN/wm-strict
mkdir -p "$STRICT"
for f in "$WM"/*; do [ "$(basename "$f")" = arrival.json ] || ln -sfn "$(realpath "$f")" "$STRICT/$(basename "$f")"; done
"$LWMNAV" calibrate arrival --run "$STRICT" --dataset "$RUN/data" --target-precision 0.97
run_set standard-strict "LWM planner + reflex (97 % STOP precision on pairs)=reflex:planner:$STRICT" --worlds 10
.venv/bin/python docs/results/imagenav/tables.py "$OUT" "$RUN/nav"
