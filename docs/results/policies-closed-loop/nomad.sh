#!/usr/bin/env bash
# NoMaD rows of docs/results/policies-closed-loop/README.md and the demo report's navigation table, after `make demo`:
# NoMaD on half A's true actions, its policy metrics, and closed-loop navigation on the demo's
# 100 held-out episodes (same seed and episode settings as the demo). Seed 0. ~15 min on 2 cores.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
D=runs/demo/data
R=runs/policies
$L train nomad --config configs/policy/nomad-tiny.yaml --data.dataset $D --train.out $R/nomad
$L eval policy --checkpoint $R/nomad --dataset $D
$L eval nav --navigators "NoMaD=nomad:$R/nomad" --episodes 100 --worlds 10 --max-steps 60 --maps 0 --out $R/nav-nomad
