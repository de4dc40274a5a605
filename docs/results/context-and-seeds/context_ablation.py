"""Does a context model's closed loop come from its past frames? (issue #21,
docs/results/context-and-seeds/README.md)

Runs a navigator spec whose model reads past frames (`model.context_frames`) twice on the
same episodes: as it is, and with its past views replaced by the current one at every step
(what it sees at an episode's first step), so that the two rows differ only by what the past
frames show. Writes OUT/nav.json like `eval nav` and prints the table.

    python docs/results/context-and-seeds/context_ablation.py --spec reflex:planner:runs/context/wm-k3 \
        --name "LWM planner k3 + reflex" --seed 0 --out runs/context/k3-ablation/seed0
"""

from __future__ import annotations

import argparse

from lwmnav.eval.benchmark import NavConfig, run_eval_nav
from lwmnav.navigate.learned import ViewHistory
from lwmnav.navigate.specs import build_navigator
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig


class PresentOnly(ViewHistory):
    """Forgets every past view before stacking: the current view fills the context."""

    def observation(self, view):
        self.clear()
        return super().observation(view)


def inner(navigator):
    """The navigator that holds the view history (through the reflex's wrapper)."""
    while not hasattr(navigator, "history") and hasattr(navigator, "navigator"):
        navigator = navigator.navigator
    if not getattr(getattr(navigator, "history", None), "frames", 0):
        raise SystemExit("the spec's model reads no past frames (model.context_frames 0): nothing to ablate")
    return navigator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", required=True)
    parser.add_argument("--name", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--worlds", type=int, default=10)
    parser.add_argument("--first-world", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    _, with_past = build_navigator(args.spec)
    _, present = build_navigator(args.spec)
    holder = inner(present)
    holder.history = PresentOnly(holder.history.frames)
    cfg = NavConfig(worlds=args.worlds, first_world=args.first_world, maps=0, out=args.out, episodes=EpisodeConfig(count=args.episodes, seed=args.seed), camera=CameraConfig(image_size=64), success=SuccessConfig(max_steps=60))
    run_eval_nav(cfg, {args.name: with_past, f"{args.name}, present view only": present})


if __name__ == "__main__":
    main()
