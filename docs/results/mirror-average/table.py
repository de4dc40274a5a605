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
from linked_tables import print_tables  # noqa: E402

#: (arm, folder under the root holding its runs)
ARMS = (("correlation-soft", "loc-long"), ("mirror", "mirror"))


def main(root: Path) -> None:
    print_tables(root, ARMS, ("wm", "nav"))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs"))
