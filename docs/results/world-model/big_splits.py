"""Splits for the 3× dataset of docs/results/world-model/README.md (mirroring section): `runs/big/data`, made by

    lwmnav sim generate --config configs/sim/default.yaml --trajectories 24 --out runs/big/data

holds the demo dataset's 256 trajectories unchanged (same seeds) and 16 more per world. This
keeps the demo's test / half A / half B lists as they are and halves the extra trajectories
into A and B (seed 0), so both datasets share the same test trajectories and test samples.

    python docs/results/world-model/big_splits.py --demo runs/demo/data --big runs/big/data
"""

import argparse
import shutil
from pathlib import Path

import numpy as np

from lwmnav.data.dataset import NavDataset, Splits

parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("--demo", default="runs/demo/data")
parser.add_argument("--big", default="runs/big/data")
args = parser.parse_args()

demo, big = NavDataset(args.demo), NavDataset(args.big)
known = set(demo.splits.test) | set(demo.splits.train_a) | set(demo.splits.train_b)
missing = known - set(big.names)
if missing:
    raise SystemExit(f"{args.big} lacks {len(missing)} of the demo's trajectories, e.g. {sorted(missing)[:3]}")
extra = sorted(set(big.names) - known)
order = np.random.default_rng(0).permutation(len(extra))
half = len(extra) // 2
big.splits = Splits(
    train_a=sorted(demo.splits.train_a + [extra[i] for i in order[:half]]),
    train_b=sorted(demo.splits.train_b + [extra[i] for i in order[half:]]),
    test=list(demo.splits.test),
)
big.write_splits()
for samples in Path(args.demo).glob("eval_samples_h*.json"):  # the same test samples
    shutil.copy(samples, Path(args.big) / samples.name)
print(f"{args.big}: test {len(big.splits.test)}, half A {len(big.splits.train_a)}, half B {len(big.splits.train_b)} trajectories")
