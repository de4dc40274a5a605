"""`lwmnav demo`: the main job on the embedded simulator, stage by stage, with a report.

simulator dataset → data check → split → encoder pretraining (relative pose of half A's
frame pairs) → world model → planning metrics → pseudo-labels of
half B → LWM policy → GRPO in the world model → BC baseline → policy metrics → closed-loop
navigation → report. Every stage is resumable: one whose outputs exist is skipped, so an
interrupted demo continues where it stopped.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from lwmnav.config import ConfigError, field, from_dict, load_yaml, merge, to_dict
from lwmnav.io import atomic_write_text

ROOT = Path(__file__).resolve().parents[2]
DEG = 57.29577951308232


@dataclass
class DemoConfig:
    out: str = field("runs/demo", help="run folder of the demo")
    sim_preset: str = field("configs/sim/default.yaml", help="simulator dataset preset")
    encoder_preset: str = field("configs/encoder/pose-tiny.yaml",
                                help="encoder pretraining preset run before the world model ('': train the world model from scratch)")
    encoder_minutes: float = field(6.0, help="wall-time limit of encoder pretraining (minutes)")
    wm_preset: str = field("configs/wm/tiny-p.yaml", help="world-model preset")
    wm_steps: int = field(1300, help="world-model training steps (0: the preset's); the cosine schedule spans them")
    wm_minutes: float = field(10.5, help="wall-time limit of world-model training (minutes)")
    label_pairs: int = field(6000, help="half-B (observation, goal) pairs to pseudo-label (0: all)")
    policy_preset: str = field("configs/policy/lwm-tiny.yaml", help="LWM policy preset")
    policy_steps: int = field(2000, help="policy training steps (0: the preset's)")
    policy_minutes: float = field(6.0, help="wall-time limit of policy training (minutes)")
    grpo_steps: int = field(120, help="GRPO steps (batches of 8 pairs x 8 sampled sequences)")
    grpo_lr: float = field(5e-5, help="GRPO learning rate")
    grpo_minutes: float = field(4.0, help="wall-time limit of GRPO (minutes)")
    bc_preset: str = field("configs/policy/bc-tiny.yaml", help="BC baseline preset")
    bc_steps: int = field(0, help="BC training steps (0: the preset's)")
    bc_minutes: float = field(5.0, help="wall-time limit of BC training (minutes)")
    nav_episodes: int = field(100, help="closed-loop episodes per navigator in held-out worlds")
    nav_worlds: int = field(10, help="held-out worlds the episodes are spread over")
    nav_max_steps: int = field(60, help="control steps per episode (each drives ≤ 2 s at ≤ 0.5 m/s)")
    seed: int = field(0, help="seed of every stage")

    def __post_init__(self) -> None:
        for name in ("encoder_minutes", "wm_minutes", "policy_minutes", "grpo_minutes", "bc_minutes"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"`{name}` must be > 0. Got {getattr(self, name)}")
        if min(self.nav_episodes, self.nav_worlds, self.nav_max_steps, self.grpo_steps) < 1 or self.label_pairs < 0:
            raise ConfigError("`nav_episodes`, `nav_worlds`, `nav_max_steps` and `grpo_steps` must be ≥ 1 and `label_pairs` ≥ 0")
        if min(self.wm_steps, self.policy_steps, self.bc_steps) < 0 or self.grpo_lr <= 0:
            raise ConfigError("`wm_steps`, `policy_steps` and `bc_steps` must be ≥ 0 and `grpo_lr` > 0")


def _preset(path: str) -> dict:
    p = Path(path)
    return load_yaml(p if p.is_absolute() or p.exists() else ROOT / p)


def _done(run_dir: Path) -> dict | None:
    """A finished training run's summary, or None (a partial run resumes from its checkpoint)."""
    summary = run_dir / "summary.json"
    if summary.is_file():
        print(f"{run_dir}: trained already, skipped")
        return json.loads(summary.read_text())
    return None


def _resume(run_dir: Path) -> bool:
    return (run_dir / "checkpoint" / "state.json").is_file()


def run_demo(cfg: DemoConfig) -> Path:
    from lwmnav.data.dataset import NavDataset
    from lwmnav.data.trajectory import check_dataset, read_manifest
    from lwmnav.eval import policy_metrics as pm
    from lwmnav.eval.episode import EvalNavConfig, eval_nav
    from lwmnav.eval.wm_metrics import EvalWMConfig, markdown_table, run_eval_wm
    from lwmnav.label import LabelConfig
    from lwmnav.sim.explore import GenerateConfig, generate_dataset
    from lwmnav.train.baselines import BCTrainRun, train_bc
    from lwmnav.train.encoder import ENCODER_FILE, EncoderPretrainRun, pretrain_encoder
    from lwmnav.train.grpo import GRPORun, train_grpo
    from lwmnav.train.policy import PolicyTrainRun, train_policy
    from lwmnav.train.wm import WMTrainRun, train_world_model

    out = Path(cfg.out)
    data_dir, encoder_dir, wm_dir = out / "data", out / "encoder", out / "wm"
    labels_path = out / "labels" / "labels_train_b.safetensors"
    policy_dir, grpo_dir, bc_dir, nav_dir = out / "policy", out / "policy-grpo", out / "bc", out / "nav"
    names = ["simulator dataset", "data check and split", "encoder pretraining (train encoder)", "world model (train wm)", "planning metrics (eval wm)",
             "pseudo-labels of half B (label)", "LWM policy (train policy)", "GRPO in the world model (train grpo)",
             "BC baseline (train bc)", "policy metrics (eval policy)", "closed-loop navigation (eval nav)", "report"]
    timings: dict[str, float] = {}
    demo_start = time.perf_counter()

    def stage(k: int) -> float:
        elapsed = (time.perf_counter() - demo_start) / 60
        print(f"\n[{k}/{len(names)}] {names[k - 1]}  (demo at {elapsed:.1f} min)", flush=True)
        return time.perf_counter()

    def trained(preset: str | dict | None, overrides: dict, steps: int = 0, model: dict | None = None) -> dict:
        """A run config: the preset (a path or its loaded dict), then ``overrides`` and, when given
        (the pretrained encoder), ``model``; training resumes when a checkpoint exists."""
        overrides["train"]["resume"] = _resume(Path(overrides["train"]["out"]))
        if steps:
            overrides["train"]["max_steps"] = steps
        if model:
            overrides["model"] = model
        if not preset:
            return overrides
        return merge(preset if isinstance(preset, dict) else _preset(preset), overrides)

    t = stage(1)
    gen = from_dict(GenerateConfig, merge(_preset(cfg.sim_preset), {"out": str(data_dir), "seed": cfg.seed}))
    generation = generate_dataset(gen)
    timings["dataset"] = time.perf_counter() - t

    t = stage(2)
    report = check_dataset(data_dir)
    print(report.summary())
    if report.errors:
        raise RuntimeError(f"{data_dir}: the generated dataset has {len(report.errors)} error(s); see above")
    if not read_manifest(data_dir).splits:
        NavDataset(data_dir, split_seed=cfg.seed).write_splits(seed=cfg.seed)
    ds = NavDataset(data_dir)
    splits = ds.splits
    print(f"splits: test {len(splits.test)}, half A {len(splits.train_a)}, half B {len(splits.train_b)} trajectories")
    timings["check"] = time.perf_counter() - t

    t = stage(3)
    wm_preset = _preset(cfg.wm_preset)
    encoder_summary = None
    if cfg.encoder_preset:
        encoder_summary = _done(encoder_dir)
        if encoder_summary is None:
            # The pretrained encoder is the world model's own: its architecture comes from the
            # world-model preset, so the two cannot disagree.
            encoder = {**wm_preset.get("model", {}).get("encoder", {}), "in_chans": 6}
            run = from_dict(EncoderPretrainRun, trained(cfg.encoder_preset, {
                "data": {"dataset": str(data_dir)}, "encoder": encoder,
                "train": {"out": str(encoder_dir), "max_minutes": cfg.encoder_minutes, "seed": cfg.seed}}))
            encoder_summary = pretrain_encoder(run)
    else:
        print("no encoder pretraining: the encoders start from scratch")
    # The world model, the LWM policy and BC all start from this encoder: the same half-A poses
    # supervised it, and every one of them may use those.
    pretrained = str(encoder_dir / ENCODER_FILE) if cfg.encoder_preset else ""
    timings["encoder"] = time.perf_counter() - t

    t = stage(4)
    wm_summary = _done(wm_dir)
    if wm_summary is None:
        run = from_dict(WMTrainRun, trained(wm_preset, {
            "data": {"dataset": str(data_dir)},
            "train": {"out": str(wm_dir), "max_minutes": cfg.wm_minutes, "seed": cfg.seed}},
            cfg.wm_steps, pretrained and {"encoder": {"weights": pretrained}}))
        wm_summary = train_world_model(run)
    horizon = load_yaml(wm_dir / "world_model.yaml")["horizon"]
    timings["world_model"] = time.perf_counter() - t

    t = stage(5)
    eval_json = wm_dir / "eval_wm.json"
    wm_eval = json.loads(eval_json.read_text()) if eval_json.is_file() else run_eval_wm(
        EvalWMConfig(checkpoint=str(wm_dir), dataset=str(data_dir), seed=cfg.seed))
    wm_table = markdown_table(wm_eval["metrics"], "LWM " + Path(cfg.wm_preset).stem)
    print(wm_table)
    timings["eval_wm"] = time.perf_counter() - t

    t = stage(6)
    quality_json = labels_path.with_suffix(".json")
    if quality_json.is_file() and "quality" in json.loads(quality_json.read_text()):
        label_summary = json.loads(quality_json.read_text())
        print(f"{labels_path}: labelled already, skipped")
    else:
        label_summary = pm.label_with_quality(LabelConfig(world_model=str(wm_dir), dataset=str(data_dir), max_pairs=cfg.label_pairs,
                                                          seed=cfg.seed, out=str(labels_path)))
    q = label_summary["quality"]
    print(f"{label_summary['pairs']} labels, quality against the true poses: PE {q['pe']:.3f} m, OE {q['oe'] * DEG:.1f}°")
    timings["label"] = time.perf_counter() - t

    t = stage(7)
    policy_summary = _done(policy_dir)
    if policy_summary is None:
        run = from_dict(PolicyTrainRun, trained(cfg.policy_preset, {
            "data": {"labels": str(labels_path), "dataset": str(data_dir)},
            "train": {"out": str(policy_dir), "max_minutes": cfg.policy_minutes, "seed": cfg.seed}},
            cfg.policy_steps, pretrained and {"encoder": {"weights": pretrained}}))
        policy_summary = train_policy(run)
    timings["policy"] = time.perf_counter() - t

    t = stage(8)
    grpo_summary = _done(grpo_dir)
    if grpo_summary is None:
        run = from_dict(GRPORun, trained(None, {
            "policy": str(policy_dir), "reward_model": str(wm_dir),
            "data": {"dataset": str(data_dir), "gap_max": horizon},
            "train": {"out": str(grpo_dir), "max_steps": cfg.grpo_steps, "max_minutes": cfg.grpo_minutes, "seed": cfg.seed,
                      "lr": cfg.grpo_lr, "batch_size": 8, "warmup_fraction": 0.0, "eval_every": 25, "workers": 1}}))
        grpo_summary = train_grpo(run, pm.true_pe_tracker(str(data_dir), horizon, run.eval.samples))
    timings["grpo"] = time.perf_counter() - t

    t = stage(9)
    bc_summary = _done(bc_dir)
    if bc_summary is None:
        run = from_dict(BCTrainRun, trained(cfg.bc_preset, {
            "data": {"dataset": str(data_dir)},
            "train": {"out": str(bc_dir), "max_minutes": cfg.bc_minutes, "seed": cfg.seed}},
            cfg.bc_steps, pretrained and {"context": {"goal_weights": pretrained}}))  # BC's (observation, goal) encoder
        bc_summary = train_bc(run)
    timings["bc"] = time.perf_counter() - t

    t = stage(10)
    policy_rows = {}
    for name, run_dir in (("LWM policy", policy_dir), ("LWM policy + GRPO", grpo_dir), ("BC", bc_dir)):
        path = run_dir / "eval_policy.json"
        result = json.loads(path.read_text()) if path.is_file() else pm.run_eval_policy(
            pm.EvalPolicyConfig(checkpoint=str(run_dir), dataset=str(data_dir), horizon=horizon, seed=cfg.seed))
        policy_rows[name] = result["metrics"]
    policy_table = pm.TABLE_HEADER + "\n" + "\n".join(pm.markdown_row(n, m) for n, m in policy_rows.items())
    print(policy_table)
    timings["eval_policy"] = time.perf_counter() - t

    t = stage(11)
    nav_json = nav_dir / "nav.json"
    if nav_json.is_file():
        nav = json.loads(nav_json.read_text())
        print(f"{nav_json}: evaluated already, skipped")
    else:
        nav = eval_nav(EvalNavConfig(
            navigators=["oracle", f"LWM policy + GRPO=policy:{grpo_dir}", f"LWM planner=planner:{wm_dir}", f"BC=bc:{bc_dir}"],
            episodes=cfg.nav_episodes, worlds=cfg.nav_worlds, max_steps=cfg.nav_max_steps, seed=cfg.seed, out=str(nav_dir),
            image_size=int(gen.image_size[0]), camera_height_m=gen.camera_height_m, fov_deg=gen.fov_deg, robot_radius_m=gen.robot_radius_m))
    from lwmnav.eval.nav_metrics import length_table
    from lwmnav.eval.nav_metrics import markdown_table as nav_markdown

    nav_table = nav_markdown(nav["metrics"])
    # nav.json of runs older than the breakdown has none
    nav_length_lines = ["SR (%) by shortest-path length:", "", length_table(nav["sr_by_length"]), ""] if "sr_by_length" in nav else []
    timings["eval_nav"] = time.perf_counter() - t

    t = stage(12)
    grpo_eval = grpo_summary.get("eval", [])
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
        (f"Encoder pretrained on the relative pose of half A's frame pairs (`{cfg.encoder_preset}`): "
         f"{encoder_summary['steps']} steps, {encoder_summary['seconds'] / 60:.1f} min. " if encoder_summary else "Encoder from scratch. ")
        + f"`{wm_dir}` ({Path(cfg.wm_preset).name}): {wm_summary['steps']} steps, {wm_summary['seconds'] / 60:.1f} min, "
        f"{wm_summary['samples_per_second']:.1f} samples/s.",
        "",
        wm_table,
        "",
        "## Pseudo-labels of half B",
        "",
        f"{label_summary['pairs']} (observation, goal) pairs of half B (gap {label_summary['gap_min']}–{label_summary['gap_max']} keyframes) "
        f"labelled by the world model in {label_summary['seconds']:.0f} s, {label_summary['label_steps']['mean']:.1f} steps per label. "
        f"Label quality against half B's true poses (read by the evaluation only): PE {q['pe']:.3f} m (median {q['pe_median']:.3f}), "
        f"OE {q['oe'] * DEG:.1f}°.",
        "",
        "## Policies on the test samples",
        "",
        f"LWM policy: {policy_summary['steps']} steps on the pseudo-labels ({policy_summary['seconds'] / 60:.1f} min). "
        f"GRPO: {grpo_summary['steps']} steps ({grpo_summary['seconds'] / 60:.1f} min), reward model `{wm_dir}`. "
        f"BC: {bc_summary['steps']} steps on half A's true actions ({bc_summary['seconds'] / 60:.1f} min).",
        "",
        policy_table,
        "",
        "PE/OE score each policy's final waypoint; BC always predicts 8 waypoints, so its final one is 8 steps ahead; "
        "\"at goal step\" scores the waypoint at the true goal's step instead (information a deployed policy does not have).",
        "",
    ]
    if grpo_eval:
        lines += [
            "GRPO true PE on a fixed subset of test samples (evaluation only) during training:",
            "",
            "| step | " + " | ".join(str(e["step"]) for e in grpo_eval) + " |",
            "|---|" + "---|" * len(grpo_eval),
            "| true PE (m) | " + " | ".join(f"{e['true_pe']:.3f}" for e in grpo_eval) + " |",
            "",
        ]
    lines += [
        "## Closed-loop navigation in held-out worlds",
        "",
        nav_table,
        "",
        *nav_length_lines,
        *[f"![episode {k}]({nav_dir.name}/{p})" for k, p in enumerate(nav.get("maps", []))],
        "",
        "## Wall time per stage",
        "",
        "| stage | seconds |",
        "|---|---|",
        *[f"| {k} | {v:.0f} |" for k, v in timings.items()],
        f"| total | {sum(timings.values()):.0f} |",
    ]
    from lwmnav.report import RunReportConfig, build_run_report

    figures = build_run_report(RunReportConfig(run=str(out)))
    lines += ["", f"Figures (compatibility surface, candidates, plans, training curves, episode maps): "
              f"`{Path(figures['markdown']).relative_to(out)}` and its self-contained copy `{Path(figures['html']).relative_to(out)}`."]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    print("\n" + wm_table + "\n\n" + policy_table + "\n\n" + nav_table)
    print(f"\nreport: {path} (demo took {(time.perf_counter() - demo_start) / 60:.1f} min)")
    return path
