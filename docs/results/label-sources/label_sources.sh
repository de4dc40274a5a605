#!/usr/bin/env bash
# Closed-loop rows of docs/results/label-sources/README.md ("What limits the LWM policy in
# closed loop"): the demo-m30 chain (m30 encoder and world model, the demo's policy presets)
# with its labels replaced.
#   ub:     6 000 half-B pairs labelled from the TRUE poses: the labels a perfect world model
#           would give (label PE ~0.02 m against the m30 world model's 0.69 m).
#   scarce: 18 000 pairs labelled by the m30 world model from 3x the unlabeled video (half B
#           of runs/big/data: the demo's 121 trajectories plus 512 more; half A, the labelled
#           data BC and the world model learn from, stays the demo's 122 trajectories).
# Each: label, LWM policy (2 000 steps, 6-min cap), GRPO in the m30 world model (120 steps),
# eval policy, then 2 x 100 held-out episodes (seeds 0 and 1, the episodes of
# docs/results/policies-closed-loop/demo-m30/nav and .../m30-seed1). Seed 0. ~50 min on 2 cores.
#
#     [SEEDS="0 1"] bash docs/results/label-sources/label_sources.sh [ub] [scarce]      # both chains when none is named
#
# Needs runs/exp/m30/{enc,wm} (docs/results/world-model/README.md, mirroring section) and runs/big/data
# (big_splits.py's header).
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
ENC=runs/exp/m30/enc/encoder.safetensors
WM=runs/exp/m30/wm

# The scarce-label dataset: runs/big/data's trajectories (linked), half A = the demo's, half B =
# everything else that is not a test trajectory; the demo's test samples.
S=runs/exp/scarce/data
if [ ! -f $S/lwmnav_dataset.yaml ]; then
  mkdir -p $S/splits
  for t in runs/big/data/w*_t*; do ln -s "$(realpath "$t")" "$S/$(basename "$t")"; done
  cp runs/big/data/lwmnav_dataset.yaml runs/big/data/eval_samples_h16.json $S/
  cp runs/demo/data/splits/train_a.txt runs/demo/data/splits/test.txt $S/splits/
  ls runs/big/data | grep '^w.*_t' | grep -v -x -f runs/demo/data/splits/train_a.txt | grep -v -x -f runs/demo/data/splits/test.txt > $S/splits/train_b.txt
fi

chain() {  # name dataset label-source pairs
  local R=runs/exp/$1
  $L label --world-model $WM --dataset $2 --source $3 --max-pairs $4 --seed 0 --out $R/labels/labels_train_b.safetensors
  $L train policy --config configs/policy/lwm-tiny.yaml --data.labels $R/labels/labels_train_b.safetensors --data.dataset $2 \
      --model.encoder.weights $ENC --train.out $R/policy --train.max-steps 2000 --train.max-minutes 6 --train.seed 0
  $L train grpo --policy $R/policy --reward-model $WM --data.dataset $2 --data.gap-max 16 --train.out $R/policy-grpo \
      --train.max-steps 120 --train.max-minutes 4 --train.seed 0 --train.lr 5e-5 --train.batch-size 8 \
      --train.warmup-fraction 0 --train.eval-every 25 --train.workers 1
  for run in policy policy-grpo; do $L eval policy --checkpoint $R/$run --dataset runs/demo/data; done
  for seed in ${SEEDS:-0 1}; do
    $L eval nav --navigators "LWM policy ($1)=policy:$R/policy,LWM policy + GRPO ($1)=policy:$R/policy-grpo" \
        --episodes 100 --worlds 10 --max-steps 60 --seed $seed --maps 0 --out $R/nav-seed$seed
  done
}

for name in ${@:-ub scarce}; do
  case $name in
    ub) chain ub runs/demo/data true_poses 6000 ;;
    scarce) chain scarce $S world_model 18000 ;;
    *) echo "unknown chain $name (ub, scarce)" >&2; exit 2 ;;
  esac
done
