#!/usr/bin/env bash
# Issue #37, later fusion with cross-view blocks, pose-pretrained (the fusion pilot's next run,
# ../fusion-pilot/): the world model's `cross_view` goal prompting (one 3-channel encoder per
# image, the observation's tokens attending to the goal's through 2 blocks, CroCo's decoder idea),
# its encoder AND blocks pose-pretrained as the demo pretrains its early-fusion encoder
# (configs/encoder/pose-tiny.yaml with --pretrain.cross-view-layers 2), then the demo's world
# model budget (1 300 steps) and its planner row on the demo's 200 episodes. Compared with the
# correlation encoder with soft matches at the same steps (../long-recipe/, 3 000 + 1 300).
# A finished step is skipped, an interrupted training resumes from its checkpoint.
set -euo pipefail
DATA=${DATA:-runs/demo/data}
HELDOUT=${HELDOUT:-runs/loc/heldout}
OUT=${OUT:-runs/cross-view}
SEEDS=${SEEDS:-0}
ENCODER_STEPS=${ENCODER_STEPS:-3000}
WM_STEPS=${WM_STEPS:-1300}
source "$(dirname "$0")/../correlation/timed.sh"

if [ ! -f "$HELDOUT/splits/test.txt" ]; then
  lwmnav sim generate --config configs/sim/default.yaml --worlds 20 --trajectories 2 --held-out true --out "$HELDOUT"
  lwmnav data split --dataset "$HELDOUT" --test-fraction 0.5
fi
resume_flag() { [ -d "$1/checkpoint" ] && echo "--train.resume true"; return 0; }

for seed in $SEEDS; do
  enc="$OUT/enc-s$seed"
  [ -f "$enc/cross_view.safetensors" ] || timed "encoder + cross-view blocks seed $seed ($ENCODER_STEPS steps)" \
    lwmnav train encoder --config configs/encoder/pose-tiny.yaml --data.dataset "$DATA" --encoder.in-chans 3 \
      --pretrain.cross-view-layers 2 --train.out "$enc" --train.seed "$seed" --train.max-steps "$ENCODER_STEPS" \
      --train.max-minutes 0 $(resume_flag "$enc")
  [ -f "$enc/eval_policy.json" ] || lwmnav eval policy --checkpoint "$enc" --dataset "$DATA"
  [ -f "$enc/eval_policy_heldout.json" ] || lwmnav eval policy --checkpoint "$enc" --dataset "$HELDOUT" --out "$enc/eval_policy_heldout.json"
  wm="$OUT/wm-s$seed"
  [ -f "$wm/model.safetensors" ] || timed "wm seed $seed ($WM_STEPS steps)" \
    lwmnav train wm --config configs/wm/tiny-p.yaml --data.dataset "$DATA" --model.goal-prompting cross_view \
      --model.encoder.weights "$enc/encoder.safetensors" --model.cross-view-weights "$enc/cross_view.safetensors" \
      --train.out "$wm" --train.seed "$seed" --train.max-steps "$WM_STEPS" --train.max-minutes 0 $(resume_flag "$wm")
  [ -f "$wm/eval_wm.json" ] || lwmnav eval wm --checkpoint "$wm" --dataset "$DATA"
  [ -f "$wm/eval_wm_heldout.json" ] || lwmnav eval wm --checkpoint "$wm" --dataset "$HELDOUT" --out "$wm/eval_wm_heldout.json"
  [ -f "$wm/arrival.json" ] || lwmnav calibrate arrival --run "$wm" --dataset "$DATA" --seed 0
  nav="$OUT/nav-s$seed"
  [ -f "$nav/nav.json" ] || timed "nav seed $seed (200 episodes)" \
    lwmnav eval nav --navigators "LWM planner + reflex (cross-view s$seed)=reflex:planner:$wm" \
      --episodes.count 200 --episodes.seed 0 --worlds 10 --success.max-steps 80 --maps 0 \
      --workers 2 --progress false --out "$nav"
done
