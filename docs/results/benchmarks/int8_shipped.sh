#!/usr/bin/env bash
# The shipped planner (pretrained/sim-lwm) exported with `--quantize int8` (7-bit weights since
# cb28977) and driven through ONNX Runtime, one intra-op thread, on the demo's benchmark (200
# episodes: seed 0, held-out worlds 0-9, STOP within 1 m, 80 steps), against the PyTorch planner's
# row on the same episodes (../pretrained/demo/nav/nav.json.gz: the float32 run the shipped float16
# weights reproduce in 200 of 200 episodes), episode by episode. DATA: the demo's dataset (its test
# frames check the export's agreement; ../pretrained/ship.sh step 1 makes it).
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
PY=${PYTHON:-.venv/bin/python}
DATA=${DATA:-runs/ship/demo/data}
OUT=${OUT:-runs/int8}
HERE="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$OUT"
export OMP_NUM_THREADS=1
# --max-goal-shift-m 5: the file is measured here whatever its agreement (the default limit is the export's acceptance rule)
[ -f "$OUT/wm-int8.onnx" ] || $L export onnx --run pretrained/sim-lwm --dataset "$DATA" --quantize int8 --max-goal-shift-m 5 --out "$OUT/wm-int8.onnx"
[ -f "$OUT/nav/nav.json" ] || $L eval nav --navigators "LWM planner ONNX int8 + reflex=reflex:onnx:$OUT/wm-int8.onnx:threads=1" \
  --episodes.count 200 --episodes.seed 0 --worlds 10 --success.max-steps 80 --maps 0 --workers 1 --progress false --out "$OUT/nav"
$PY - "$HERE/../pretrained/demo/nav" "$OUT" <<'PY'
import sys
from lwmnav.eval.benchmark import read_nav_json
from lwmnav.navigate.onnx import OnnxNavigator
torch_dir, out = sys.argv[1:3]
a = OnnxNavigator(f"{out}/wm-int8.onnx").info.quantization["agreement"]
print(f"export agreement on {a['pairs']} test-frame pairs: |dscore| max {a['max_abs_diff']:.3g}, median {a['median_abs_diff']:.2g}; "
      f"the same plan on {a['argmax_agree']} of {a['pairs']}; goal pose moved {a['goal_shift_m_mean']:.3f} m on average")
t = {r["episode"]: r for r in read_nav_json(torch_dir)["records"] if r["navigator"] == "LWM planner + reflex"}
q = {r["episode"]: r for r in read_nav_json(out + "/nav")["records"]}
assert sorted(t) == sorted(q), "not the same episodes"
for name, runs in (("PyTorch float32", t), ("ONNX Runtime int8", q)):
    print(f"{name:18s} SR {100 * sum(r['success'] for r in runs.values()) / len(runs):.1f} %, "
          f"SPL {sum(r['spl'] for r in runs.values()) / len(runs):.3f}")
print(f"same outcome in {sum(t[k]['success'] == q[k]['success'] for k in q)} of {len(q)} episodes; "
      f"won by int8 only {sum(q[k]['success'] and not t[k]['success'] for k in q)}, by PyTorch only {sum(t[k]['success'] and not q[k]['success'] for k in q)}")
PY
