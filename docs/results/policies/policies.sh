#!/usr/bin/env bash
# The runs behind docs/results/policies/README.md (Table 2 and Fig. 4 analogues), after `make demo`
# and `lwmnav ablate --config configs/ablate/sim.yaml` (whose DINO-WM and NWM-small cells are
# reused here). Every source labels the same PAIRS half-B pairs (evenly spread, seed 0); the
# same LWM token policy is trained on each label set, then improved by GRPO with the demo's
# tiny-p world model as the reward (β = BETA, 0.1: with the default 0.01 the per-token KL to
# the initial policy was still rising at 5 nats after 120 steps). One CPU job at a time; ~50 min
# on 2 cores, plus ~20 min for NWM-small's labels.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
D=runs/demo/data
R=runs/policies
PAIRS=${PAIRS:-300}
BETA=${BETA:-0.1}
SOURCES=${SOURCES:-tiny-p tiny dino-wm nwm true}   # label sources, in this order
DINO=${DINO:-$(ls -d runs/ablate/cells/dino_wm-* 2>/dev/null | head -1)}
NWM=${NWM:-$(ls -d runs/ablate/cells/nwm-* 2>/dev/null | head -1)}
for run in runs/demo/wm "$DINO" "$NWM"; do
  [ -n "$run" ] && [ -f "$run/summary.json" ] || { echo "missing world model run '$run': run make demo and lwmnav ablate first" >&2; exit 1; }
done
mkdir -p $R
log() { echo "[$(date -u +%H:%M:%S)] $*"; }

if [ ! -f $R/wm-tiny/summary.json ]; then
  log "world model tiny (no goal prompting, no pretraining; 14 min)"
  $L train wm --config configs/wm/tiny.yaml --data.dataset $D --train.out $R/wm-tiny --train.max-steps 1800 --train.max-minutes 14
fi
[ -f $R/wm-tiny/eval_wm.json ] || $L eval wm --checkpoint $R/wm-tiny --dataset $D

declare -A WM=([tiny-p]=runs/demo/wm [tiny]=$R/wm-tiny [dino-wm]=$DINO [nwm]=$NWM)
for src in $SOURCES; do
  labels=$R/labels-$src-$PAIRS.safetensors
  if [ ! -f "${labels%.safetensors}.json" ]; then
    log "labels of $PAIRS half-B pairs from $src"
    if [ $src = true ]; then
      # the upper bound: labels from half B's true poses (tokenised with the demo's vocabulary)
      $L label --world-model runs/demo/wm --dataset $D --source true_poses --max-pairs $PAIRS --out $labels
    else
      $L label --world-model ${WM[$src]} --dataset $D --max-pairs $PAIRS --out $labels
    fi
  fi
  if [ ! -f $R/policy-$src-$PAIRS/eval_policy.json ]; then
    log "policy on the $src labels"
    $L train policy --config configs/policy/lwm-tiny.yaml --data.labels $labels --data.dataset $D \
       --train.out $R/policy-$src-$PAIRS --train.max-steps 800 --train.max-minutes 4
    $L eval policy --checkpoint $R/policy-$src-$PAIRS --dataset $D
  fi
  G=$R/policy-$src-$PAIRS-grpo-b$BETA
  if [ ! -f $G/eval_policy.json ]; then
    log "GRPO from the $src-label policy, tiny-p world model as the reward, β $BETA"
    $L train grpo --policy $R/policy-$src-$PAIRS --reward-model runs/demo/wm --data.dataset $D --data.gap-max 16 \
       --train.out $G --train.max-steps 120 --train.lr 5e-5 --train.eval-every 25 --train.max-minutes 4 --grpo.kl-beta $BETA
    $L eval policy --checkpoint $G --dataset $D
  fi
done

log "Fig. 4 analogue (every source whose GRPO run is finished)"
runs=""
for src in tiny-p tiny dino-wm nwm true; do
  G=$R/policy-$src-$PAIRS-grpo-b$BETA
  [ -f $G/eval_policy.json ] && runs+="${runs:+,}$src labels=$R/policy-$src-$PAIRS:$G"
done
$L report grpo --out "$(dirname "$0")/grpo" --runs "$runs"
log "done"
