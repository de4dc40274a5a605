#!/usr/bin/env bash
# The blind floor (issue #21, docs/results/blind-floor/README.md): `ahead` drives straight ahead whatever
# it sees; with the bumper reflex (`reflex:ahead`) it wanders the world as a bump-and-turn robot.
# The standard episodes (seeds 0 and 1), worlds 10-49 and route mode (seed 0), as every
# learned navigator's rows in contacts_reflex.sh. No model: about a minute per 100 episodes.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
OUT=${OUT:-runs/contacts/blind}
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
NAV="--image-size 64 --max-steps 60 --maps 0"
BLIND="ahead,ahead + reflex=reflex:ahead"
for seed in 0 1; do
  [ -f $OUT/seed$seed/nav.json ] || { log "seed $seed"; $L eval nav $NAV --episodes 100 --worlds 10 --seed $seed \
    --navigators "$BLIND" --out $OUT/seed$seed; }
done
[ -f $OUT/worlds10-49/nav.json ] || { log "worlds 10-49"; $L eval nav $NAV --episodes 200 --worlds 40 --first-world 10 --seed 0 \
  --navigators "$BLIND" --out $OUT/worlds10-49; }
[ -f $OUT/seed0-route/nav.json ] || { log "seed 0, route mode"; $L eval nav $NAV --episodes 100 --worlds 10 --seed 0 \
  --subgoal-spacing-m 2 --navigators "ahead + reflex=reflex:ahead" --out $OUT/seed0-route; }
log done
