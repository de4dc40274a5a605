#!/usr/bin/env bash
# Carry ship.sh's training runs over to the next sitting: runs/ does not survive a lost machine,
# so a run still training is committed with its newest checkpoint (weights, optimiser and
# schedule state: `--train.resume` continues at the same step, learning rate and batch), a
# finished one with its weights, summary and evaluations (`lwmnav runs copy`: no older
# checkpoint, no TensorBoard events; the paths are kept as runs/ship/…, which ship.sh's step 0
# rewrites to its $OUT). Stop the training first, after a checkpoint (every 500 steps;
# checkpoint/state.json names the step): a run that is still training is refused.
#   usage: bash docs/results/pretrained/carry.sh RUN...   (e.g. runs/ship/enc-correlation-soft-s1)
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
for run in "$@"; do
  run=${run%/}
  dest="$HERE/sittings/$(basename "$run")"
  lwmnav runs copy "$run" "$dest" --keep-paths --skip tb --overwrite
  if [ -f "$run/summary.json" ]; then
    what="finished: $(python -c 'import json,sys; s=json.load(open(sys.argv[1])); print(s["steps"], "steps")' "$run/summary.json")"
  else
    [ -f "$dest/checkpoint/state.json" ] || { echo "$run: neither finished nor checkpointed" >&2; rm -rf "$dest"; exit 2; }
    what="checkpoint at step $(python -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$dest/checkpoint/state.json")"
  fi
  echo "$run → $dest ($what, $(du -sh "$dest" | cut -f1))"
done
