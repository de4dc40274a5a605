"""The closed-loop pairs study's tables (README.md): the correlation-soft encoder pose-pretrained
3 000 steps on the dataset's pairs alone (the long-recipe study's runs, runs/loc-long) against
the same with a quarter of its pairs closed-loop states (runs/loc-cl), offline and in closed loop,
with the paired comparison on the same 200 episodes. It reads both roots through the correlation
study's table code. Usage: python docs/results/closed-loop-pairs/table.py [runs]
(or the committed copies: python docs/results/closed-loop-pairs/table.py docs/results/closed-loop-pairs/records)"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from linked_tables import print_tables  # noqa: E402

#: (arm, folder under the root holding its runs)
ARMS = (("correlation-soft", "loc-long"), ("correlation-soft-closed-loop", "loc-cl"))


def main(root: Path) -> None:
    print_tables(root, ARMS, ("enc", "wm", "nav"))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs"))
