#!/usr/bin/env bash
# Lever of issue #21: a larger image (docs/results/image-128/README.md). The demo's planner pipeline at
# 128x128 instead of 64x64: the demo's simulator preset rendered at 128 px, the demo's encoder
# pretraining and world model with a 16 px conv stem (4 stride-2 convs, so the Transformer
# still sees 8x8 tokens), the same step counts (encoder 1 100, world model 1 300), seed 0;
# then eval wm and the planner with and without the reflex on the standard episodes (seeds 0
# and 1) at 128 px. Every stage is skipped when its output exists.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
OUT=${OUT:-runs/contacts/image128}
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
ARCH="--encoder.image-size 128 --encoder.patch-size 16"
[ -f $OUT/data/lwmnav_dataset.yaml ] || { log "data"; $L sim generate --config configs/sim/default.yaml --image-size 128 --out $OUT/data; }
[ -d $OUT/data/splits ] || { log "split"; $L data split --dataset $OUT/data; }
[ -f $OUT/encoder/encoder.safetensors ] || { log "encoder"; $L train encoder --config runs/demo/encoder/config.yaml \
  --data.dataset $OUT/data $ARCH --train.out $OUT/encoder; }
[ -f $OUT/encoder/eval_policy.json ] || { log "encoder PE"; $L eval policy --checkpoint $OUT/encoder --dataset $OUT/data \
  --out $OUT/encoder/eval_policy.json; }
[ -f $OUT/wm/model.safetensors ] || { log "world model"; $L train wm --config runs/demo/wm/config.yaml --data.dataset $OUT/data \
  --model.encoder.image-size 128 --model.encoder.patch-size 16 --model.encoder.weights $OUT/encoder/encoder.safetensors --train.out $OUT/wm; }
[ -f $OUT/wm/eval_wm.json ] || { log "eval wm"; $L eval wm --checkpoint $OUT/wm --dataset $OUT/data; }
for seed in 0 1; do
  [ -f $OUT/seed$seed/nav.json ] || { log "seed $seed"; $L eval nav --image-size 128 --max-steps 60 --episodes 100 --worlds 10 --seed $seed \
    --maps 0 --navigators "LWM planner=planner:$OUT/wm,LWM planner + reflex=reflex:planner:$OUT/wm" --out $OUT/seed$seed; }
done
log done
