"""Issue #37's offline targets (README.md): the world models of the shipped sets and of the
12 000-step recipe's two seeds on the 800 samples of the held-out worlds (`eval wm`, each file's
PE, its ratio to its own prior, ACC3 and PE by the goal's bearing), against the targets.
Usage: python docs/results/pretrained/heldout_table.py"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: (label, eval_wm JSON on the held-out worlds)
ROWS = (("6 000-step set (shipped before, float16)", HERE / "demo-6000" / "eval_wm_heldout.json"),
        ("12 000-step seed 0 (float32 run)", HERE / "records" / "wm-correlation-soft-s0" / "eval_wm_heldout.json"),
        ("12 000-step seed 1 (float32 run)", HERE / "records" / "wm-correlation-soft-s1" / "eval_wm_heldout.json"),
        ("**12 000-step set, seed 1 (shipped, float16)**", HERE / "eval_wm_heldout.json"))


def main() -> None:
    print("| world model | samples | PE (m) | prior (m) | × prior | ACC3 (%) | 0–15° | 15–45° | 45–90° | 90–180° |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    samples = None
    for label, file in ROWS:
        result = json.loads(file.read_text(encoding="utf-8"))
        m = result["metrics"]
        # the same samples for every row; each row keeps its own eval wm prior (they agree to 1e-4 m)
        if samples is not None and (result["samples_file"], m["acc3_samples"]) != samples:
            raise SystemExit(f"{file}: other samples ({result['samples_file']}, {m['acc3_samples']}) than the rows above ({samples})")
        samples = (result["samples_file"], m["acc3_samples"])
        bearings = " | ".join(f"{b['pe']:.3f}" for b in m["by_goal_bearing"])
        print(f"| {label} | {m['acc3_samples']} | {m['pe']:.3f} | {m['pe_prior']:.3f} | {m['pe'] / m['pe_prior']:.2f}× | "
              f"{100 * m['acc3']:.1f} | {bearings} |")
    print("| target | | | | ≤ 0.5× | ≥ 75 | ≤ 0.2 | | ≤ 0.8 | ≤ 0.8 |")


if __name__ == "__main__":
    main()
