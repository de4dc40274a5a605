#!/usr/bin/env bash
# Mirror averaging (`mirror_average: true`): the long-recipe study's world models (seeds 0-2,
# $BASE/wm-correlation-soft-sN), unchanged but for that setting, scored offline and in closed loop.
#   per seed: $OUT/wm-mirror-sN, the run's files linked and its world_model.yaml with
#   `mirror_average: true` (no arrival rule: it is calibrated anew), then `eval wm` on the demo's
#   test samples and on held-out worlds, then ../correlation/closed_loop.sh (arm mirror): the
#   arrival rule on the demo's test pairs and the demo's 200 episodes as `LWM planner + reflex`.
# One process at a time; a finished step (its JSON present) is skipped, so the script resumes.
set -euo pipefail
BASE=${BASE:-runs/loc-long}
DATA=${DATA:-runs/demo/data}
HELDOUT=${HELDOUT:-runs/loc/heldout}
export OUT=${OUT:-runs/mirror}
SEEDS=${SEEDS:-0 1 2}
HERE=$(dirname "$0")
source "$HERE/../correlation/timed.sh"

for seed in $SEEDS; do
  src="$BASE/wm-correlation-soft-s$seed"
  wm="$OUT/wm-mirror-s$seed"
  if [ ! -f "$wm/world_model.yaml" ]; then
    mkdir -p "$wm"
    for f in candidates.safetensors config.yaml model.safetensors summary.json tokenizer.safetensors vocabulary.json; do
      ln -sf "$(realpath "$src/$f")" "$wm/$f"
    done
    python -c 'import sys, yaml; cfg = yaml.safe_load(open(sys.argv[1])); cfg["mirror_average"] = True; yaml.safe_dump(cfg, open(sys.argv[2], "w"), sort_keys=False)' \
      "$src/world_model.yaml" "$wm/world_model.yaml"
  fi
  [ -f "$wm/eval_wm.json" ] || timed "eval wm mirror s$seed" lwmnav eval wm --checkpoint "$wm" --dataset "$DATA"
  [ -f "$wm/eval_wm_heldout.json" ] || timed "eval wm heldout mirror s$seed" lwmnav eval wm --checkpoint "$wm" --dataset "$HELDOUT" --out "$wm/eval_wm_heldout.json"
done
ARMS=mirror SEEDS="$SEEDS" DATA="$DATA" bash "$HERE/../correlation/closed_loop.sh"
