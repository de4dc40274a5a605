"""NoMaD's benchmark rows (../README.md): the shipped NoMaD and the two before it, each
`NoMaD + reflex` on the demo's 200 episodes, paired over the same episodes, beside the demo's
own rows of the same benchmark (../demo/nav/), each paired against the shipped NoMaD.
Usage: python docs/results/pretrained/nomad/table.py"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lwmnav.eval.benchmark import read_nav_json
from lwmnav.eval.nav_metrics import paired_text, row_successes

HERE = Path(__file__).resolve().parent
ROWS = (("NoMaD at 59e84d6 (a53ae2b demo's 1 100-step goal encoder)", HERE / "nav-59e84d6" / "nav.json.gz", "NoMaD + reflex"),
        ("NoMaD at f820f3c (the 6 000-step set's sim-encoder)", HERE / "nav-f820f3c" / "nav.json.gz", "NoMaD + reflex"),
        ("NoMaD of the 12 000-step set (its sim-encoder, shipped)", HERE / "nav-12000" / "nav.json.gz", "NoMaD + reflex"),
        ("BC + reflex (sim-bc, the demo's row)", HERE.parent / "demo" / "nav" / "nav.json.gz", "BC + reflex"),
        ("LWM planner + reflex (sim-lwm, the demo's row)", HERE.parent / "demo" / "nav" / "nav.json.gz", "LWM planner + reflex"))

SHIPPED = 2  # the row the others are paired against


def row(file: Path, name: str) -> tuple[dict, np.ndarray]:
    return row_successes(read_nav_json(file), name)



def main() -> None:
    print("| row | SR (%) | SPL | STOP precision (%) | early STOPs (%) | arrived, no STOP (%) | final dist. (m) | paired against the shipped NoMaD (95 % interval) |")
    print("|---|---|---|---|---|---|---|---|")
    base = row(ROWS[SHIPPED][1], ROWS[SHIPPED][2])[1]
    for label, file, name in ROWS:
        m, s = row(file, name)
        print(f"| {label} | {100 * m['sr']:.1f} | {m['spl']:.3f} | {100 * m['stop_precision']:.0f} | {100 * m['early_stop_rate']:.0f} | "
              f"{100 * m['arrived_no_stop_rate']:.0f} | {m['final_distance_m']:.2f} | {'—' if label == ROWS[SHIPPED][0] else paired_text(s - base)} |")


if __name__ == "__main__":
    main()
