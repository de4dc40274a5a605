#!/usr/bin/env bash
# Carry ship.sh's training runs over to the next sitting: runs/ does not survive a lost machine,
# so a run still training is committed as its config and its newest checkpoint (weights,
# optimiser and schedule state: `--train.resume` continues at the same step, learning rate and
# batch), a finished one as its weights, config, summary and evaluations. ship.sh restores them
# (its step 0). Stop the training first, after a checkpoint (every 500 steps; state.json names
# the step).
#   usage: bash docs/results/pretrained/carry.sh RUN...   (e.g. runs/ship/enc-correlation-soft-s1)
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
for run in "$@"; do
  run=${run%/}
  [ -f "$run/config.yaml" ] || { echo "$run: no config.yaml, not a training run" >&2; exit 2; }
  dest="$HERE/sittings/$(basename "$run")"
  rm -rf "$dest.tmp" && mkdir -p "$dest.tmp"
  if [ -f "$run/summary.json" ]; then   # its files, config.yaml among them
    find "$run" -maxdepth 1 -type f \( -name '*.safetensors' -o -name '*.json' -o -name '*.yaml' -o -name '*.md' \) -exec cp {} "$dest.tmp/" \;
    what="finished: $(python -c 'import json,sys; s=json.load(open(sys.argv[1])); print(s["steps"], "steps")' "$run/summary.json")"
  else
    [ -f "$run/checkpoint/state.json" ] || { echo "$run: neither finished nor checkpointed" >&2; exit 2; }
    cp "$run/config.yaml" "$dest.tmp/" && cp -r "$run/checkpoint" "$dest.tmp/"
    what="checkpoint at step $(python -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$run/checkpoint/state.json")"
  fi
  rm -rf "$dest" && mv "$dest.tmp" "$dest"
  echo "$run → $dest ($what, $(du -sh "$dest" | cut -f1))"
done
