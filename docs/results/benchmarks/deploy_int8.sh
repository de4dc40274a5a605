#!/usr/bin/env bash
# What dynamic int8 costs the exported planner (issue #25): the demo's world model exported with
# `--quantize int8` (the export prints and records its agreement with PyTorch float32 on 64
# test-frame pairs), then
# * driven through ONNX Runtime on the demo's own 100 episodes (seed 0), against the PyTorch
#   planner of the demo's nav stage on the same episodes (runs/demo/nav/nav.json), episode by
#   episode as deploy.sh does for float32;
# * PE/OE on the demo's standard test sample list (what `eval wm` scores), of float32 and
#   int8 files alike: ranked by compatibility alone (--contact-weight 0, what eval wm ranks by,
#   so the float32 file must give runs/demo/wm/eval_wm.json's PE) and by the planner's own
#   C + λ·log(1 − p + ε).
# One intra-op thread throughout, as deploy.sh. INT8_ARGS goes to both int8 exports, e.g.
# INT8_ARGS="--max-goal-shift-m 0.3" to measure a file that the default acceptance rule refuses.
set -euo pipefail
L=${LWMNAV:-.venv/bin/lwmnav}
PY=${PYTHON:-.venv/bin/python}
R=${DEMO:-runs/demo}
OUT=${OUT:-runs/deploy_int8}
mkdir -p $OUT
[ -f $OUT/wm-int8.onnx ] || $L export onnx --run $R/wm --out $OUT/wm-int8.onnx --quantize int8 ${INT8_ARGS:-}
[ -f $OUT/wm.onnx ] || $L export onnx --run $R/wm --out $OUT/wm.onnx
[ -f $OUT/wm-c-int8.onnx ] || $L export onnx --run $R/wm --out $OUT/wm-c-int8.onnx --quantize int8 --contact-weight 0 ${INT8_ARGS:-}
[ -f $OUT/wm-c.onnx ] || $L export onnx --run $R/wm --out $OUT/wm-c.onnx --contact-weight 0
[ -f $OUT/nav/nav.json ] || $L eval nav --image-size 64 --max-steps 60 --episodes 100 --worlds 10 --seed 0 \
  --navigators "LWM planner (ONNX int8)=onnx:$OUT/wm-int8.onnx:threads=1" --out $OUT/nav
[ -f $OUT/pe.json ] || $PY - "$R/data" "$OUT" <<'PY'
import json, sys
from lwmnav.eval.exported import evaluate_planner_file
data, out = sys.argv[1:3]
rows = {name: evaluate_planner_file(f"{out}/{name}.onnx", data, intra_op_threads=1) for name in ("wm-c", "wm-c-int8", "wm", "wm-int8")}
json.dump(rows, open(f"{out}/pe.json", "w"), indent=1)
PY
$PY - "$R" "$OUT" <<'PY'
import json, sys
from lwmnav.navigate.onnx import OnnxNavigator
demo, out = sys.argv[1:3]
a = OnnxNavigator(f"{out}/wm-int8.onnx").info.quantization["agreement"]
print(f"export agreement, int8 against PyTorch float32 on {a['inputs']} (measured on {a['measured_on']}): |Δscore| max "
      f"{a['max_abs_diff']:.3g}, median {a['median_abs_diff']:.2g}; the same plan (i*, j*) on {a['argmax_agree']} of {a['pairs']}; "
      f"goal pose moved {a['goal_shift_m_mean']:.3f} m on average (limit {a['max_goal_shift_m']:.3f} m), {a['goal_shift_m_max']:.3f} m at most")
torch_run, int8_run = json.load(open(f"{demo}/nav/nav.json")), json.load(open(f"{out}/nav/nav.json"))
t = {r["episode"]: r for r in torch_run["records"] if r["navigator"] == "LWM planner"}
q = {r["episode"]: r for r in int8_run["records"]}
if sorted(t) != sorted(q):
    sys.exit(f"the episodes differ: {len(t)} PyTorch, {len(q)} int8 (is {demo}/nav/nav.json of seed 0, 100 episodes?)")
same = sum(t[k]["success"] == q[k]["success"] for k in q)
for name, runs in (("PyTorch float32", t), ("ONNX Runtime int8", q)):
    sr = 100 * sum(r["success"] for r in runs.values()) / len(runs)
    spl = sum(r["spl"] for r in runs.values()) / len(runs)
    print(f"{name:18s} SR {sr:.0f} %, SPL {spl:.3f}")
print(f"same outcome in {same} of {len(q)} episodes")
pe = json.load(open(f"{out}/pe.json"))
wm = json.load(open(f"{demo}/wm/eval_wm.json"))["metrics"]
print(f"PE on {pe['wm-c']['samples']} test samples ({pe['wm-c']['samples_file']}):")
rows = [("eval wm: PyTorch float32, C alone", wm)]
rows += [(f"ONNX Runtime {what}", pe[name]) for name, what in (
    ("wm-c", "float32, C alone"), ("wm-c-int8", "int8, C alone"), ("wm", "float32, the planner's λ"), ("wm-int8", "int8, the planner's λ"))]
for what, r in rows:
    print(f"  {what:40s} PE {r['pe']:.3f} m (median {r['pe_median']:.3f}), OE {r['oe']:.3f} rad")
PY
