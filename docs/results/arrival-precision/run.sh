#!/usr/bin/env bash
# Issue #37: the shipped planner's arrival rule at other precisions, chosen in training worlds.
#   1. a copy of the shipped world model (pretrained/sim-lwm; a shipped folder is read-only);
#   2. its pairs rule (`lwmnav calibrate arrival` on the demo's test pairs) at each precision of
#      PRECISIONS, each kept as arrival-pP.json;
#   3. the watched rollouts of its planner in training worlds (`calibrate arrival --on episodes`:
#      200 episodes of worlds 0-9, episode seed 1, the benchmark's rules; the rule it chooses there
#      is kept too, as arrival-episodes.json);
#   4. choose.py: every pairs rule replayed on those rollouts; the precision of most successes is
#      chosen (selection.json), never on the benchmark's episodes;
#   5. the benchmark's row `LWM planner + reflex` with the chosen rule on the demo's 200 episodes
#      (held-out worlds 0-9, episode seed 0), against the shipped rule's row of the 6 000-step demo;
#   6. a diagnostic (below).
# DATA is the demo's dataset (`lwmnav demo` makes it in its first stage; its test split is what the
# shipped rule was calibrated on). Each step is skipped when its output exists, so it resumes.
set -euo pipefail
DATA=${DATA:-runs/demo/data}
OUT=${OUT:-runs/arrival-precision}
PRECISIONS=${PRECISIONS:-0.80 0.85 0.90 0.95 0.98}
HERE="$(dirname "$0")"
source "$HERE/../correlation/timed.sh"

mkdir -p "$OUT"
wm="$OUT/sim-lwm"
[ -d "$wm" ] || cp -r "$(python -c 'from lwmnav.pretrained import resolve_run; print(resolve_run("pretrained/sim-lwm"))')" "$wm"
[ -f "$OUT/arrival-shipped.json" ] || cp "$wm/arrival.json" "$OUT/arrival-shipped.json"
for p in $PRECISIONS; do
  [ -f "$OUT/arrival-p$p.json" ] && continue
  lwmnav calibrate arrival --run "$wm" --dataset "$DATA" --seed 0 --target-precision "$p"
  cp "$wm/arrival.json" "$OUT/arrival-p$p.json"
done
if [ ! -f "$OUT/arrival-episodes.json" ]; then
  cp "$OUT/arrival-shipped.json" "$wm/arrival.json"   # the rule the episodes search reports against
  timed "watched rollouts, training worlds (200 episodes)" lwmnav calibrate arrival --run "$wm" --on episodes
  cp "$wm/arrival.json" "$OUT/arrival-episodes.json"
fi
python "$HERE/choose.py" "$OUT"
cp "$OUT/arrival-chosen.json" "$wm/arrival.json"
nav="$OUT/nav-chosen"
[ -f "$nav/nav.json" ] || timed "nav, chosen rule (200 episodes)" \
  lwmnav eval nav --navigators "LWM planner + reflex=reflex:planner:$wm" \
    --episodes.count 200 --episodes.seed 0 --worlds 10 --success.max-steps 80 --maps 0 \
    --workers 2 --progress false --out "$nav"
# 6. a diagnostic, read after the choice: the planner watched on the benchmark's own episodes, where
#    table.py replays every rule (not a selection: the chosen rule's row is step 5's)
watched="$OUT/nav-watched"
[ -f "$watched/nav.json" ] || timed "nav, watched (200 episodes)" \
  lwmnav eval nav --navigators "watched=reflex:planner:$wm:arrival=watch" \
    --episodes.count 200 --episodes.seed 0 --worlds 10 --success.max-steps 80 --maps 0 \
    --workers 2 --progress false --out "$watched"
python "$HERE/table.py" "$OUT"
