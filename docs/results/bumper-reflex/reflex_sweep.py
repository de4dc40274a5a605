"""The bumper reflex's two settings, swept for the demo's LWM planner on the standard
episodes (issue #21, docs/results/bumper-reflex/README.md). One `lwmnav eval nav` run per setting:

    .venv/bin/python docs/results/bumper-reflex/reflex_sweep.py --run runs/demo/wm --seed 0 --out runs/contacts/reflex-sweep
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lwmnav.eval.benchmark import EvalNavConfig, run_eval_nav
from lwmnav.navigate.specs import build_navigator
from lwmnav.navigate.reflex import BumperReflex
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig

SETTINGS = [(90.0, 0.4), (135.0, 0.4), (110.0, 0.8), (150.0, 0.6)]  # (escape_deg, escape_m); the default is (110, 0.4)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", default="runs/demo/wm")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", default="runs/contacts/reflex-sweep")
    args = ap.parse_args()
    _, planner = build_navigator(f"planner:{args.run}")
    navigators = {f"reflex {deg:g}° {m:g} m": BumperReflex(planner, escape_deg=deg, escape_m=m) for deg, m in SETTINGS}
    cfg = EvalNavConfig(navigators=list(navigators), worlds=10, maps=0, out=str(Path(args.out) / f"seed{args.seed}"), episodes=EpisodeConfig(count=args.episodes, seed=args.seed), success=SuccessConfig(max_steps=60), camera=CameraConfig(image_size=64))
    result = run_eval_nav(cfg, navigators)
    print(json.dumps({name: {"sr": m["sr"], "contact": m["contact_step_fraction"]} for name, m in result["metrics"].items()}, indent=1))


if __name__ == "__main__":
    main()
