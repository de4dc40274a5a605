#!/usr/bin/env bash
# Copy what the tables are made from out of the run folders (OUT, default runs/loc) into this
# folder's records/: each run's eval JSON/MD files, summary.json and config.yaml (no weights),
# acc_bound.py's tables and wall.txt, closed_loop.sh's nav tables, records and arrival rules; then write tables.md with table.py.
set -euo pipefail
OUT=${OUT:-runs/loc}
HERE=docs/results/correlation
for run in "$OUT"/enc-* "$OUT"/wm-*; do
  [ -f "$run/summary.json" ] || continue  # a run still training
  dest="$HERE/records/$(basename "$run")"
  mkdir -p "$dest"
  cp "$run"/summary.json "$run"/config.yaml "$dest"/
  cp "$run"/eval_*.json "$run"/eval_*.md "$dest"/ 2>/dev/null || true
done
for nav in "$OUT"/nav-*; do  # closed_loop.sh's rows: the table, the records compressed
  [ -f "$nav/nav.json" ] || continue
  dest="$HERE/records/$(basename "$nav")"
  mkdir -p "$dest"
  cp "$nav"/nav.md "$dest"/
  gzip -n -9 -c "$nav"/nav.json > "$dest"/nav.json.gz
done
for wm in "$OUT"/wm-*; do  # the planners' arrival rules (closed_loop.sh)
  [ -f "$wm/arrival.json" ] && cp "$wm"/arrival.json "$HERE/records/$(basename "$wm")"/
done
cp "$OUT"/acc_bound_*.json "$OUT"/acc_bound_*.md "$OUT"/wall.txt "$HERE/records/"
python "$HERE/table.py" "$HERE/records" > "$HERE/tables.md"
