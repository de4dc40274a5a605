"""The rows of contacts.md from saved `eval nav` runs: per navigator, SR / SPL / share of steps
in contact with the goal in sight, occluded and overall, and the failure classes.

    .venv/bin/python docs/results/contacts_table.py docs/results/demo/nav/nav.json docs/results/contacts/*/nav.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(path: Path) -> list[str]:
    run = json.loads(path.read_text())
    cfg = run["config"]
    where = f"seed {cfg['seed']}, worlds {cfg['first_world']}–{cfg['first_world'] + cfg['worlds'] - 1}"
    out = []
    for name in run["navigators"]:
        s, f = run["by_sight"][name], run["failures"][name]

        def cell(cls: str) -> str:
            m = s[cls]
            return "—" if not m["episodes"] else f"{100 * m['sr']:.0f} % / {100 * m['contact_step_fraction']:.0f} %"

        out.append(f"| {name} | {where} | {s['all']['episodes']} | {cell('in_sight')} ({s['in_sight']['episodes']}) | "
                   f"{cell('occluded')} ({s['occluded']['episodes']}) | {cell('all')} | {s['all']['spl']:.2f} | "
                   f"{f['pinned']} / {f['near_goal']} / {f['out_of_view']} / {f['wandered']} | {run['seconds'] / 60:.1f} |")
    return out


def main() -> None:
    print("| navigator | episodes from | n | in sight: SR / contact (n) | occluded: SR / contact (n) | all: SR / contact | SPL "
          "| failures: pinned / near goal / out of view / wandered | run min |")
    print("|---|---|---|---|---|---|---|---|---|")
    for arg in sys.argv[1:]:
        for line in rows(Path(arg)):
            print(line)


if __name__ == "__main__":
    main()
