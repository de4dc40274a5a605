"""The deep-encoder pilot's tables (README.md): the demo's correlation encoder with soft matches
(2 Transformer layers above the volume; the long-recipe study's 3 000 + 1 300-step runs,
runs/loc-long, seeds 0-2) against the same with 4 layers (runs/deep), the encoder alone, its
world model offline and its planner in closed loop, through the correlation study's table code.
Usage: python docs/results/deep-encoder/table.py [runs]
(or the committed copies: python docs/results/deep-encoder/table.py docs/results/deep-encoder/records)"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from linked_tables import print_tables  # noqa: E402

#: (arm, folder under the root holding its runs); the first is the paired comparison's base
ARMS = (("correlation-soft", "loc-long"), ("correlation-soft-deep", "deep"))


def main(root: Path) -> None:
    print_tables(root, ARMS, ("enc", "wm", "nav"))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs"))
