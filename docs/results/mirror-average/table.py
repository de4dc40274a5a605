"""The mirror-averaging study's tables (README.md): the long-recipe study's world models
(runs/loc-long, seeds 0-2) as trained against the same weights scoring each pair and its mirror
image (runs/mirror), offline and in closed loop, with the paired comparison on the same 200
episodes. It reads both roots through the correlation study's table code.
Usage: python docs/results/mirror-average/table.py [runs]
(or the committed copies: python docs/results/mirror-average/table.py docs/results/mirror-average/records)"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from linked_tables import correlation_tables, linked  # noqa: E402

HERE = Path(__file__).resolve().parent
#: (arm, folder under the root holding its wm-ARM-sN and nav-ARM-sN)
ARMS = (("correlation-soft", "loc-long"), ("mirror", "mirror"))


def main(root: Path) -> None:
    runs = {}
    for arm, folder in ARMS:
        where = root / folder
        if not where.is_dir():  # the committed copies: the baseline's are the long-recipe study's records
            where = HERE.parent / "long-recipe" / "records" / folder
        for prefix in ("wm", "nav"):
            runs.update({run.name: run for run in sorted(where.glob(f"{prefix}-{arm}-s[0-9]*"))})
    with linked(runs) as view:  # one folder, as the correlation study's runs sit in one
        correlation_tables(tuple(arm for arm, _ in ARMS)).main(view)


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs"))
