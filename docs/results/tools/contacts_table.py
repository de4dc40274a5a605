"""The rows of the contact studies' tables (issue #21) from saved `eval nav` runs: per
navigator, SR / SPL / share of steps in contact with the goal in sight, occluded and overall,
and the failure classes.

    .venv/bin/python docs/results/tools/contacts_table.py docs/results/contact-events/*/nav.json.gz

With ``--pool`` the runs' episodes are pooled per navigator name (e.g. seeds 0 and 1 of the
standard benchmark: 200 episodes), one row each. A run is its ``nav.json`` or the ``nav.json.gz``
the results folders keep.
"""

from __future__ import annotations

import sys
from pathlib import Path

from lwmnav.eval.benchmark import read_nav_json


def row(name: str, where: str, s: dict, f: dict, minutes: str, digits: int = 0) -> str:
    """One table row from a navigator's goal-class metrics ``s`` and failure classes ``f``."""

    def cell(cls: str) -> str:
        m = s[cls]
        return "—" if not m["episodes"] else f"{100 * m['sr']:.{digits}f} % / {100 * m['contact_step_fraction']:.0f} %"

    return (f"| {name} | {where} | {s['all']['episodes']} | {cell('in_sight')} ({s['in_sight']['episodes']}) | "
            f"{cell('occluded')} ({s['occluded']['episodes']}) | {cell('all')} | {s['all']['spl']:.2f} | "
            f"{f['pinned']} / {f['near_goal']} / {f['out_of_view']} / {f['wandered']} | {minutes} |")


def rows(path: Path) -> list[str]:
    run = read_nav_json(path)
    cfg = run["config"]
    where = f"seed {cfg['seed']}, worlds {cfg['first_world']}–{cfg['first_world'] + cfg['worlds'] - 1}"
    return [row(name, where, run["by_sight"][name], run["failures"][name], f"{run['seconds'] / 60:.1f}") for name in run["navigators"]]


def pooled(paths: list[Path]) -> list[str]:
    from lwmnav.eval.nav_metrics import EpisodeRecord, failure_taxonomy, sight_metrics

    by_name: dict[str, list] = {}
    for path in paths:
        for r in read_nav_json(path)["records"]:
            by_name.setdefault(r["navigator"], []).append(EpisodeRecord.from_json(r))
    return [row(name, f"{len(paths)} runs pooled", sight_metrics(recs), failure_taxonomy(recs), "—", digits=1)
            for name, recs in by_name.items()]


def main() -> None:
    args = sys.argv[1:]
    paths = [Path(a) for a in args if a != "--pool"]
    print("| navigator | episodes from | n | in sight: SR / contact (n) | occluded: SR / contact (n) | all: SR / contact | SPL "
          "| failures: pinned / near goal / out of view / wandered | run min |")
    print("|---|---|---|---|---|---|---|---|---|")
    for line in pooled(paths) if "--pool" in args else [line for path in paths for line in rows(path)]:
        print(line)


if __name__ == "__main__":
    main()
