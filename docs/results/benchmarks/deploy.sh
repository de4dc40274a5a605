#!/usr/bin/env bash
# Closed-loop parity of the exported planner (issue #25): the demo's world model exported to
# ONNX, then driven through ONNX Runtime on the demo's own 100 episodes (seed 0), against the
# PyTorch planner of the demo's nav stage on the same episodes (runs/demo/nav/nav.json).
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/deploy}
mkdir -p $OUT
[ -f $OUT/wm.onnx ] || $L export onnx --run $R/wm --out $OUT/wm.onnx
[ -f $OUT/nav/nav.json ] || $L eval nav --image-size 64 --max-steps 60 --episodes 100 --worlds 10 --seed 0 \
  --navigators "LWM planner (ONNX)=onnx:$OUT/wm.onnx:threads=1" --out $OUT/nav
python3 - "$R/nav/nav.json" "$OUT/nav/nav.json" <<'PY'
import json, sys
torch_run, onnx_run = (json.load(open(p)) for p in sys.argv[1:3])
a = {r["episode"]: r["success"] for r in torch_run["records"] if r["navigator"] == "LWM planner"}
b = {r["episode"]: r["success"] for r in onnx_run["records"]}
same = sum(a[k] == b[k] for k in b)
print(f"SR PyTorch {100 * sum(a.values()) / len(a):.0f} %, ONNX Runtime {100 * sum(b.values()) / len(b):.0f} %; "
      f"same outcome in {same} of {len(b)} episodes")
PY
