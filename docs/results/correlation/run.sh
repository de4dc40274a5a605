#!/usr/bin/env bash
# Issue #37 item 2: early fusion through a correlation volume (`encoder.kind correlation`)
# against the demo's early fusion (`conv`), each arm over training seeds 0-2, scored on the demo's
# 520 test samples and on held-out worlds.
#   stage encoder: the demo's pose pretraining (configs/encoder/pose-tiny.yaml, 1 100 steps),
#                  then `eval policy` (the encoder's own goal-pose estimate as a plan);
#   stage wm:      the demo's world model (configs/wm/tiny-p.yaml, 1 300 steps) on that encoder,
#                  then `eval wm`.
# Arms: conv (the demo's), correlation, correlation-soft (correlation with soft matches),
# correlation-soft-reverse (the same, half its pose pairs read backwards: --data.reverse 0.5),
# correlation-soft-closed-loop (the same, a quarter of its pose pairs closed-loop states from
# $CLOSED_LOOP, `lwmnav data closed-loop`: docs/results/closed-loop-pairs/), correlation-soft-deep
# (the same with 4 Transformer layers above the volume instead of 2: docs/results/deep-encoder/).
# One process at a time; a finished step (its JSON present) is skipped and an interrupted training
# continues from its checkpoint, so the script resumes.
set -euo pipefail
DATA=${DATA:-runs/demo/data}
HELDOUT=${HELDOUT:-runs/loc/heldout}
OUT=${OUT:-runs/loc}
STAGES=${STAGES:-encoder wm}
SEEDS=${SEEDS:-0 1 2}
ARMS=${ARMS:-conv correlation}
ENCODER_STEPS=${ENCODER_STEPS:-1100}
WM_STEPS=${WM_STEPS:-1300}

if [ ! -f "$HELDOUT/splits/test.txt" ]; then
  lwmnav sim generate --config configs/sim/default.yaml --worlds 20 --trajectories 2 --held-out true --out "$HELDOUT"
  lwmnav data split --dataset "$HELDOUT" --test-fraction 0.5
fi

pose_data_flags() {  # pose_data_flags ARM: the arm's pose pairs, as flags of train encoder
  case $1 in
    *-reverse) echo "--data.reverse 0.5" ;;
    *-closed-loop) echo "--data.closed-loop ${CLOSED_LOOP:?set CLOSED_LOOP to a closed-loop pairs folder} --data.closed-loop-share ${CLOSED_LOOP_SHARE:-0.25}" ;;
  esac
}

encoder_flags() {  # encoder_flags ARM PREFIX: the arm's encoder as flags of the section PREFIX
  case $1 in
    conv|correlation) echo "--$2.kind $1" ;;
    correlation-soft|correlation-soft-reverse|correlation-soft-closed-loop) echo "--$2.kind correlation --$2.soft-matches true" ;;
    correlation-soft-deep) echo "--$2.kind correlation --$2.soft-matches true --$2.depth 4" ;;
    *) echo "unknown arm $1" >&2; exit 2 ;;
  esac
}

resume_flag() {  # resume_flag RUN: continue an interrupted training run from its checkpoint
  [ -d "$1/checkpoint" ] && echo "--train.resume true"
  return 0
}

source "$(dirname "$0")/timed.sh"

for stage in $STAGES; do
  for seed in $SEEDS; do
    for arm in $ARMS; do
      enc="$OUT/enc-$arm-s$seed"
      if [ "$stage" = encoder ]; then
        [ -f "$enc/encoder.safetensors" ] || timed "encoder $arm seed $seed ($ENCODER_STEPS steps)" \
          lwmnav train encoder --config configs/encoder/pose-tiny.yaml --data.dataset "$DATA" $(encoder_flags "$arm" encoder) $(pose_data_flags "$arm") \
            --train.out "$enc" --train.seed "$seed" --train.max-steps "$ENCODER_STEPS" --train.max-minutes 0 $(resume_flag "$enc")
        [ -f "$enc/eval_policy.json" ] || lwmnav eval policy --checkpoint "$enc" --dataset "$DATA"
        [ -f "$enc/eval_policy_heldout.json" ] || lwmnav eval policy --checkpoint "$enc" --dataset "$HELDOUT" --out "$enc/eval_policy_heldout.json"
      else
        wm="$OUT/wm-$arm-s$seed"
        [ -f "$wm/model.safetensors" ] || timed "wm $arm seed $seed ($WM_STEPS steps)" \
          lwmnav train wm --config configs/wm/tiny-p.yaml --data.dataset "$DATA" $(encoder_flags "$arm" model.encoder) \
            --model.encoder.weights "$enc/encoder.safetensors" \
            --train.out "$wm" --train.seed "$seed" --train.max-steps "$WM_STEPS" --train.max-minutes 0 $(resume_flag "$wm")
        [ -f "$wm/eval_wm.json" ] || lwmnav eval wm --checkpoint "$wm" --dataset "$DATA"
        [ -f "$wm/eval_wm_heldout.json" ] || lwmnav eval wm --checkpoint "$wm" --dataset "$HELDOUT" --out "$wm/eval_wm_heldout.json"
      fi
    done
  done
done
