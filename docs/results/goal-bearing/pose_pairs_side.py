"""The pose-pretrained encoder on its own kind of pairs (issue #21, docs/results/goal-bearing/README.md):
600 pairs of one split, the second frame 1-16 keyframes later on the same trajectory, as the
pretraining draws them (no mirroring). Per class of true distance with the second frame inside
the 90° view: the correlation of the estimated bearing with the true one, how often the
estimate puts it on the right side (> 10° off the heading), and the median position error; to
set against goal_bearing.py's closed-loop states. Prints the rows.

    python docs/results/goal-bearing/pose_pairs_side.py ENCODER_RUN [--split test] [--dataset runs/demo/data]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from lwmnav.data.dataset import NavDataset
from lwmnav.data.samples import PosePairs
from lwmnav.runs import image_preparation
from lwmnav.models.registry import load_pose_pretrainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("encoder")
    parser.add_argument("--split", default="test")
    parser.add_argument("--dataset", default="runs/demo/data")
    parser.add_argument("--pairs", type=int, default=600)
    args = parser.parse_args()
    torch.set_num_threads(1)
    encoder = load_pose_pretrainer(args.encoder)
    pairs = PosePairs(NavDataset(args.dataset).labeled(args.split), image_preparation(encoder.image_size, 0.0), 1, 16, 3, 0)
    chosen = np.random.default_rng(0).choice(len(pairs), min(args.pairs, len(pairs)), replace=False)
    true, guess = [], []
    with torch.no_grad():
        for i in chosen:
            pair = pairs[int(i)]
            true.append(pair["pose"][:2].numpy())
            guess.append(encoder(pair["image"][None], pair["view"][None])[0, :2].numpy())
    true, guess = np.array(true), np.array(guess)
    bearing, estimated = (np.degrees(np.arctan2(a[:, 1], a[:, 0])) for a in (true, guess))
    dist = np.hypot(*true.T)
    print(f"{args.encoder}, {args.split}, {len(true)} pairs")
    for lo, hi in ((0, 1), (1, 2), (2, 9)):
        m = (np.abs(bearing) < 45) & (dist >= lo) & (dist < hi)
        side = m & (np.abs(bearing) > 10)
        print(f"in the view, {lo}-{hi} m: {m.sum()} pairs, bearing correlation {np.corrcoef(bearing[m], estimated[m])[0, 1]:.2f}, "
              f"right side {np.mean(np.sign(estimated[side]) == np.sign(bearing[side])):.2f}, "
              f"median PE {np.median(np.hypot(*(true[m] - guess[m]).T)):.2f} m")


if __name__ == "__main__":
    main()
