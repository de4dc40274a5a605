#!/usr/bin/env bash
# The runs behind docs/results/policies.md (Table 2 and Fig. 4 analogues), after `make demo`.
# Reuses the demo's dataset, tiny-p world model, its labels, policy and GRPO run (runs/demo);
# adds the tiny world model (no goal prompting), the true-pose upper bound, their policies and
# GRPO from each. One CPU job at a time; seed 0 throughout. ~35 min on 2 cores.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
D=runs/demo/data
R=runs/policies
mkdir -p $R
log() { echo "[$(date -u +%H:%M:%S)] $*"; }

log "world model tiny (same budget as the demo's tiny-p)"
$L train wm --config configs/wm/tiny.yaml --data.dataset $D --train.out $R/wm-tiny --train.max-steps 1800 --train.max-minutes 14
$L eval wm --checkpoint $R/wm-tiny --dataset $D

log "labels of half B: tiny world model, and the true-pose upper bound"
$L label --world-model $R/wm-tiny --dataset $D --max-pairs 6000 --out $R/labels-tiny.safetensors
$L label --world-model runs/demo/wm --dataset $D --source true_poses --max-pairs 6000 --out $R/labels-true.safetensors

for src in tiny true; do
  log "policy on $src labels"
  $L train policy --config configs/policy/lwm-tiny.yaml --data.labels $R/labels-$src.safetensors --data.dataset $D \
     --train.out $R/policy-$src --train.max-steps 2000 --train.max-minutes 6
  $L eval policy --checkpoint $R/policy-$src --dataset $D
done

for src in tiny true; do
  log "GRPO from the $src-label policy, tiny-p world model as the reward"
  $L train grpo --policy $R/policy-$src --reward-model runs/demo/wm --data.dataset $D --data.gap-max 16 \
     --train.out $R/policy-$src-grpo --train.max-steps 120 --train.lr 5e-5 --train.eval-every 25 --train.max-minutes 4
  $L eval policy --checkpoint $R/policy-$src-grpo --dataset $D
done

log "Fig. 4 analogue"
$L report grpo --out docs/results/grpo --runs \
  "LWM tiny-p labels=runs/demo/policy:runs/demo/policy-grpo,LWM tiny labels=$R/policy-tiny:$R/policy-tiny-grpo,true-pose labels=$R/policy-true:$R/policy-true-grpo"
log "done"
