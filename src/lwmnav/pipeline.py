"""`lwmnav demo`: the main job on the embedded simulator, stage by stage, with a report.

simulator dataset → data check → split → world model → planning metrics → report.
Pseudo-labels, policy, GRPO and closed-loop navigation join as they are built; the report
lists them as not yet available rather than printing anything in their place. Every stage is
resumable: one whose outputs exist is skipped, so an interrupted demo continues.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from lwmnav.config import ConfigError, field, from_dict, load_yaml, merge, to_dict
from lwmnav.io import atomic_write_text

ROOT = Path(__file__).resolve().parents[2]
PENDING_STAGES = ["pseudo-labels from half B", "LWM policy", "GRPO in the world model", "closed-loop navigation"]


@dataclass
class DemoConfig:
    out: str = field("runs/demo", help="run folder of the demo")
    sim_preset: str = field("configs/sim/default.yaml", help="simulator dataset preset")
    wm_preset: str = field("configs/wm/tiny-p.yaml", help="world-model preset")
    wm_minutes: float = field(30.0, help="wall-time limit of world-model training (minutes); the preset sets the steps")
    seed: int = field(0, help="seed of every stage")

    def __post_init__(self) -> None:
        if self.wm_minutes <= 0:
            raise ConfigError(f"`wm_minutes` must be > 0. Got {self.wm_minutes}")


def _preset(path: str) -> dict:
    p = Path(path)
    return load_yaml(p if p.is_absolute() or p.exists() else ROOT / p)


def run_demo(cfg: DemoConfig) -> Path:
    from lwmnav.data.dataset import NavDataset
    from lwmnav.data.trajectory import check_dataset, read_manifest
    from lwmnav.eval.wm_metrics import EvalWMConfig, markdown_table, run_eval_wm
    from lwmnav.sim.explore import GenerateConfig, generate_dataset
    from lwmnav.train.wm import WMTrainRun, train_world_model

    out = Path(cfg.out)
    data_dir, wm_dir = out / "data", out / "wm"
    stages = 5
    timings: dict[str, float] = {}

    def stage(k: int, name: str) -> float:
        print(f"\n[{k}/{stages}] {name}", flush=True)
        return time.perf_counter()

    t = stage(1, "simulator dataset")
    gen = from_dict(GenerateConfig, merge(_preset(cfg.sim_preset), {"out": str(data_dir), "seed": cfg.seed}))
    generation = generate_dataset(gen)
    timings["dataset"] = time.perf_counter() - t

    t = stage(2, "data check and split")
    report = check_dataset(data_dir)
    print(report.summary())
    if report.errors:
        raise RuntimeError(f"{data_dir}: the generated dataset has {len(report.errors)} error(s); see above")
    manifest = read_manifest(data_dir)
    if not manifest.splits:
        NavDataset(data_dir, split_seed=cfg.seed).write_splits(seed=cfg.seed)
    splits = NavDataset(data_dir).splits
    print(f"splits: test {len(splits.test)}, half A {len(splits.train_a)}, half B {len(splits.train_b)} trajectories")
    timings["check"] = time.perf_counter() - t

    t = stage(3, "world model (train wm)")
    run = from_dict(
        WMTrainRun,
        merge(_preset(cfg.wm_preset), {"data": {"dataset": str(data_dir)}, "train": {"out": str(wm_dir), "max_minutes": cfg.wm_minutes, "seed": cfg.seed}}),
    )
    if (wm_dir / "summary.json").is_file():
        print(f"{wm_dir}: trained already, skipped")
        wm_summary = json.loads((wm_dir / "summary.json").read_text())
    else:
        run.train.resume = (wm_dir / "checkpoint" / "state.json").is_file()
        wm_summary = train_world_model(run)
    timings["world_model"] = time.perf_counter() - t

    t = stage(4, "planning metrics (eval wm)")
    eval_json = wm_dir / "eval_wm.json"
    if eval_json.is_file():
        result = json.loads(eval_json.read_text())
    else:
        result = run_eval_wm(EvalWMConfig(checkpoint=str(wm_dir), dataset=str(data_dir), seed=cfg.seed))
    table = markdown_table(result["metrics"], "LWM " + Path(cfg.wm_preset).stem)
    print(table)
    timings["eval_wm"] = time.perf_counter() - t

    t = stage(5, "report")
    lines = [
        "# lwmnav demo report",
        "",
        f"Config: `{json.dumps(to_dict(cfg))}`",
        "",
        "## Dataset",
        "",
        f"`{data_dir}`: {report.trajectories} trajectories, {report.keyframes} keyframes, {report.path_length_m:.0f} m of travel, "
        f"{gen.worlds} training worlds; split test {len(splits.test)} / A {len(splits.train_a)} / B {len(splits.train_b)}. "
        + (
            f"Generated {generation['trajectories']} trajectories in this run at {generation['keyframes_per_s']:.0f} keyframes/s."
            if generation["trajectories"]
            else f"All {generation['skipped']} trajectories were already generated (resumed run)."
        ),
        "",
        "## World model: planning metrics on the test samples",
        "",
        f"`{wm_dir}` ({Path(cfg.wm_preset).name}): {wm_summary['steps']} steps, {wm_summary['seconds'] / 60:.1f} min, "
        f"{wm_summary['samples_per_second']:.1f} samples/s.",
        "",
        table,
        "",
        "## Not yet available",
        "",
        *[f"- {s}" for s in PENDING_STAGES],
        "",
        "## Wall time per stage",
        "",
        "| stage | seconds |",
        "|---|---|",
        *[f"| {k} | {v:.0f} |" for k, v in timings.items()],
    ]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    print(f"\nreport: {path}")
    return path
