#!/usr/bin/env bash
# Long-range navigation on topological maps (issue #24): the demo's world model maps three prior
# 150 m traversals of each held-out world, then navigates 10-40 m episodes with its LWM planner
# as local navigator; the same episodes with the goal image only, with a single-path map, and
# with route mode's privileged handover. Then the first 50 of the standard 2-8 m benchmark's episodes
# (seed 0, the demo's own), to read the occluded class. Seed 0 throughout.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/topomap}
EPISODES=${EPISODES:-20}
STANDARD_EPISODES=${STANDARD_EPISODES:-50}
$L eval nav --config configs/nav/topomap.yaml --episodes $EPISODES --seed 0 --out $OUT/long --maps 4 \
  --navigators "LWM topomap=topomap:$R/wm,LWM topomap without shortcuts=topomap:$R/wm:shortcuts=false,LWM planner (goal image only)=planner:$R/wm,LWM planner + route handover (privileged)=route:planner:$R/wm"
$L eval nav --config configs/nav/topomap.yaml --min-m 2 --max-m 8 --max-steps 60 --episodes $STANDARD_EPISODES --length-edges-m 3,4,6 --seed 0 \
  --out $OUT/standard --maps 0 --navigators "LWM topomap=topomap:$R/wm"
