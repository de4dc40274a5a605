#!/usr/bin/env bash
# The sliding-contact lever of docs/results/sliding-contacts/README.md: the demo preset with bump legs that slide along the
# obstacle (explore.bump_slide_m 0.2,1.2) before backing up, the world model retrained on it
# from the demo's own encoder and with the demo's wm config, then the planner on the standard
# benchmark (seeds 0 and 1). ~13 min on 2 quiet cores.
set -euo pipefail
mkdir -p ${OUT:-runs/contacts/sliding}

L=.venv/bin/lwmnav
E=${OUT:-runs/contacts/sliding}
D=${DEMO:-runs/demo}
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
log generate
$L sim generate --config configs/sim/default.yaml --explore.bump-slide-m 0.2,1.2 --out $E/data --workers 2 --progress false
$L data split --dataset $E/data --seed 0
log train wm
$L train wm --config $D/wm/config.yaml --data.dataset $E/data --model.encoder.weights $D/encoder/encoder.safetensors --train.out $E/wm
log eval wm
$L eval wm --checkpoint $E/wm --dataset $E/data
log nav seed 0
$L eval nav --image-size 64 --max-steps 60 --episodes 100 --worlds 10 --seed 0 --navigators "LWM planner (sliding data)=planner:$E/wm" --out $E/nav-seed0
log nav seed 1
$L eval nav --image-size 64 --max-steps 60 --episodes 100 --worlds 10 --seed 1 --navigators "LWM planner (sliding data)=planner:$E/wm" --out $E/nav-seed1
log done
