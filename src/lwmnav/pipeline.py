"""`lwmnav demo`: the main job on the embedded simulator, stage by stage, with a report.

simulator dataset → data check → split → encoder pretraining (relative pose of half A's
frame pairs) → world model → planning metrics → pseudo-labels of
half B → LWM policy → GRPO in the world model → BC baseline → policy metrics → closed-loop
navigation → report. Every stage is resumable: one whose outputs exist is skipped, so an
interrupted demo continues where it stopped.

:data:`STAGES` lists the stages in order; each is a function of the :class:`Demo` that reads
what the earlier ones left in it and adds its own results. Training stages are capped by wall
time (``*_minutes``) as well as steps, so on a busy machine they reach fewer steps; the report
opens with the stages that hit their cap, and ``--steps-only`` lifts every cap.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from lwmnav.config import ConfigError, field, from_dict, load_yaml, merge, to_dict
from lwmnav.io import atomic_write_text
from lwmnav.runs import RunDir
from lwmnav.arrival import rule_path
from lwmnav.data.check import check_dataset
from lwmnav.data.dataset import NavDataset
from lwmnav.data.trajectory import read_manifest
from lwmnav.eval import policy_metrics as pm
from lwmnav.eval.benchmark import CameraConfig, EvalNavConfig, SuccessConfig, eval_nav, nav_tables
from lwmnav.eval.nav_metrics import markdown_table as nav_markdown
from lwmnav.eval.wm_metrics import EvalWMConfig, markdown_table, run_eval_wm
from lwmnav.io import atomic_write_json
from lwmnav.label import LabelConfig
from lwmnav.machine import head_commit
from lwmnav.eval.calibrate import CalibrateArrivalConfig, calibrate_arrival
from lwmnav.navigate.reflex import ESCAPE_DEG, ESCAPE_M
from lwmnav.report import RunReportConfig, build_run_report
from lwmnav.sim.episodes import EpisodeConfig
from lwmnav.sim.generate import GenerateConfig, generate_dataset
from lwmnav.train.baselines import BCTrainRun, train_bc
from lwmnav.train.encoder import EncoderPretrainRun, pretrain_encoder
from lwmnav.train.grpo import GRPORun, train_grpo
from lwmnav.train.policy import PolicyTrainRun, train_policy
from lwmnav.train.wm import WMTrainRun, train_world_model

ROOT = Path(__file__).resolve().parents[2]
DEG = 57.29577951308232


@dataclass
class DemoConfig:
    out: str = field("", help="run folder of the demo ('': runs/demo, or runs/demo-pretrained with --pretrained)")
    sim_preset: str = field("configs/sim/default.yaml", help="simulator dataset preset")
    encoder_preset: str = field("configs/encoder/pose-tiny.yaml",
                                help="encoder pretraining preset run before the world model ('': train the world model from scratch)")
    encoder_steps: int = field(3000, help="encoder pretraining steps (0: the preset's): 3 000 steps put the world model 0.06 m closer than 1 100 (docs/results/long-recipe)")
    encoder_minutes: float = field(14.0, help="wall-time limit of encoder pretraining (minutes)")
    wm_preset: str = field("configs/wm/tiny-p-correlation-soft.yaml", help="world-model preset")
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
    nav_episodes: int = field(200, help="closed-loop episodes per navigator in held-out worlds (200: SR to about ±3.5 points)")
    nav_worlds: int = field(10, help="held-out worlds the episodes are spread over")
    nav_workers: int = field(2, help="processes running the benchmark's worlds side by side (one torch thread each)")
    nav_max_steps: int = field(80, help="control steps per episode (each drives ≤ 2 s at ≤ 0.5 m/s, nominally 0.4 m): 32 m, over 3x the hardest stratum's 10 m")
    seed: int = field(0, help="seed of every stage")
    steps_only: bool = field(False, help="run every training stage to its step count, ignoring the *_minutes caps "
                             "(results comparable across machines; a fresh --out, since capped stages are not continued)")
    pretrained: bool = field(False, help="no training: evaluate the shipped models (`lwmnav pretrained`) on a regenerated copy of "
                             "the demo's test split, run a reduced benchmark and the report (lwmnav.pretrained.demo)")
    pretrained_nav_episodes: int = field(20, help="closed-loop episodes per navigator with --pretrained (sized to the 10-minute "
                                         "budget on 2 cores; the report states the SR's resolution at that count)")

    def __post_init__(self) -> None:
        if not self.out:
            # the shipped models' results go beside, never over, a trained demo's
            self.out = "runs/demo-pretrained" if self.pretrained else "runs/demo"
        if self.pretrained_nav_episodes < 1:
            raise ConfigError(f"`pretrained_nav_episodes` must be ≥ 1. Got {self.pretrained_nav_episodes}")
        for name in ("encoder_minutes", "wm_minutes", "policy_minutes", "grpo_minutes", "bc_minutes"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"`{name}` must be > 0. Got {getattr(self, name)}")
        if min(self.nav_episodes, self.nav_worlds, self.nav_max_steps, self.grpo_steps) < 1 or self.label_pairs < 0:
            raise ConfigError("`nav_episodes`, `nav_worlds`, `nav_max_steps` and `grpo_steps` must be ≥ 1 and `label_pairs` ≥ 0")
        if min(self.encoder_steps, self.wm_steps, self.policy_steps, self.bc_steps) < 0 or self.grpo_lr <= 0:
            raise ConfigError("`encoder_steps`, `wm_steps`, `policy_steps` and `bc_steps` must be ≥ 0 and `grpo_lr` > 0")


def load_preset(path: str) -> dict:
    p = Path(path)
    return load_yaml(p if p.is_absolute() or p.exists() else ROOT / p)


class Demo:
    """One demo run: its config, its folders, and what each stage leaves for the later ones."""

    def __init__(self, cfg: DemoConfig):
        self.cfg = cfg
        self.out = Path(cfg.out)
        self.data_dir, self.encoder_dir, self.wm_dir = self.out / "data", self.out / "encoder", self.out / "wm"
        self.labels_path = self.out / "labels" / "labels_train_b.safetensors"
        self.policy_dir, self.grpo_dir, self.bc_dir = self.out / "policy", self.out / "policy-grpo", self.out / "bc"
        self.nav_dir = self.out / "nav"
        self.start = time.perf_counter()
        # the code that runs is the commit checked out now, not the one checked out when it ends
        self.commit = head_commit()
        self.timings: dict[str, float] = {}
        # name → (training summary, its wall-time cap in minutes), for the report's cap lines
        self.training: dict[str, tuple[dict, float]] = {}
        self.results: dict[str, Any] = {}

    def done(self, run_dir: Path) -> dict | None:
        """A finished training run's summary, or None (a partial run resumes from its checkpoint)."""
        summary = RunDir(run_dir).summary()
        if summary is None:
            return None
        if self.cfg.steps_only and summary.get("stopped_early"):
            raise ConfigError(f"{run_dir}: an earlier demo stopped this stage at its wall-time cap ({summary['steps']} of "
                              f"{summary['total_steps']} steps); --steps-only needs a fresh --out (or that folder removed)")
        print(f"{run_dir}: trained already, skipped")
        return summary

    def run_config(self, preset: str | dict | None, overrides: dict, steps: int = 0, model: dict | None = None) -> dict:
        """A training run's config: the preset (a path or its loaded dict), then ``overrides`` and,
        when given (the pretrained encoder), ``model``; it resumes when a checkpoint exists."""
        train_overrides = overrides["train"]
        train_overrides["resume"] = RunDir(train_overrides["out"]).has_checkpoint()
        if self.cfg.steps_only:
            train_overrides["max_minutes"] = 0.0
        if steps:
            train_overrides["max_steps"] = steps
        if model:
            overrides["model"] = model
        if not preset:
            return overrides
        return merge(preset if isinstance(preset, dict) else load_preset(preset), overrides)

    def trained(self, name: str, run_dir: Path, minutes: float, train: Callable[[], dict]) -> dict:
        """The summary of the stage's training run: read when finished, else from ``train()``."""
        summary = self.done(run_dir)
        if summary is None:
            summary = train()
        self.training[name] = (summary, 0.0 if self.cfg.steps_only else minutes)
        return summary


# ---------------------------------------------------------------------------------------
# The stages, in order


def dataset_stage(demo: Demo) -> None:
    gen = from_dict(GenerateConfig, merge(load_preset(demo.cfg.sim_preset), {"out": str(demo.data_dir), "seed": demo.cfg.seed}))
    demo.results["generator"] = gen
    demo.results["generation"] = generate_dataset(gen)


def check_stage(demo: Demo) -> None:
    report = check_dataset(demo.data_dir)
    print(report.summary())
    if report.errors:
        raise RuntimeError(f"{demo.data_dir}: the generated dataset has {len(report.errors)} error(s); see above")
    if not read_manifest(demo.data_dir).splits:
        NavDataset(demo.data_dir, split_seed=demo.cfg.seed).write_splits(seed=demo.cfg.seed)
    splits = NavDataset(demo.data_dir).splits
    print(f"splits: test {len(splits.test)}, half A {len(splits.train_a)}, half B {len(splits.train_b)} trajectories")
    demo.results.update(check=report, splits=splits)


def encoder_stage(demo: Demo) -> None:
    cfg = demo.cfg
    demo.results["wm_preset"] = wm_preset = load_preset(cfg.wm_preset)
    demo.results["encoder_summary"] = None
    # The world model, the LWM policy and BC all start from this encoder: the same half-A poses
    # supervised it, and every one of them may use those.
    demo.results["pretrained"] = str(RunDir(demo.encoder_dir).encoder_file) if cfg.encoder_preset else ""
    if not cfg.encoder_preset:
        print("no encoder pretraining: the encoders start from scratch")
        return

    def train() -> dict:
        # The pretrained encoder is the world model's own: its architecture comes from the
        # world-model preset, so the two cannot disagree.
        encoder = {**wm_preset.get("model", {}).get("encoder", {}), "in_chans": 6}
        return pretrain_encoder(from_dict(EncoderPretrainRun, demo.run_config(cfg.encoder_preset, {
            "data": {"dataset": str(demo.data_dir)}, "encoder": encoder,
            "train": {"out": str(demo.encoder_dir), "max_minutes": cfg.encoder_minutes, "seed": cfg.seed}}, cfg.encoder_steps)))

    demo.results["encoder_summary"] = demo.trained("encoder pretraining", demo.encoder_dir, cfg.encoder_minutes, train)


def world_model_stage(demo: Demo) -> None:
    cfg, pretrained = demo.cfg, demo.results["pretrained"]
    demo.results["wm_summary"] = demo.trained("world model", demo.wm_dir, cfg.wm_minutes, lambda: train_world_model(from_dict(
        WMTrainRun, demo.run_config(demo.results["wm_preset"], {
            "data": {"dataset": str(demo.data_dir)},
            "train": {"out": str(demo.wm_dir), "max_minutes": cfg.wm_minutes, "seed": cfg.seed}},
            cfg.wm_steps, pretrained and {"encoder": {"weights": pretrained}}))))
    demo.results["horizon"] = RunDir(demo.wm_dir).model_config("world_model")["horizon"]


def planning_metrics_stage(demo: Demo) -> None:
    eval_json = RunDir(demo.wm_dir).eval_file("wm")
    wm_eval = json.loads(eval_json.read_text()) if eval_json.is_file() else run_eval_wm(
        EvalWMConfig(checkpoint=str(demo.wm_dir), dataset=str(demo.data_dir), seed=demo.cfg.seed))
    demo.results["wm_table"] = markdown_table(wm_eval["metrics"], "LWM " + Path(demo.cfg.wm_preset).stem)
    demo.results["wm_metrics"] = wm_eval["metrics"]
    print(demo.results["wm_table"])
    demo.results["wm_arrival"] = calibrated_arrival(demo, demo.wm_dir)


def calibrated_arrival(demo: Demo, run_dir: Path) -> dict:
    """The run's arrival rule (``lwmnav calibrate arrival`` on the test split's pairs), made once."""
    from dataclasses import asdict


    if rule_path(run_dir).is_file():
        data = json.loads(rule_path(run_dir).read_text())
        print(f"{rule_path(run_dir)}: calibrated already, skipped")
        return data
    rule = calibrate_arrival(CalibrateArrivalConfig(run=str(run_dir), dataset=str(demo.data_dir), seed=demo.cfg.seed))["rule"]
    return asdict(rule)


def label_stage(demo: Demo) -> None:
    cfg, labels_path = demo.cfg, demo.labels_path
    quality_json = labels_path.with_suffix(".json")
    if quality_json.is_file() and "quality" in json.loads(quality_json.read_text()):
        label_summary = json.loads(quality_json.read_text())
        print(f"{labels_path}: labelled already, skipped")
    else:
        label_summary = pm.label_with_quality(LabelConfig(world_model=str(demo.wm_dir), dataset=str(demo.data_dir),
                                                          max_pairs=cfg.label_pairs, seed=cfg.seed, out=str(labels_path),
                                                          stop=True))  # STOP where the world model's arrival rule says so
    q = label_summary["quality"]
    print(f"{label_summary['pairs']} labels, quality against the true poses: PE {q['pe']:.3f} m, OE {q['oe'] * DEG:.1f}°")
    demo.results["label_summary"] = label_summary


def pretrained_family(demo: Demo) -> dict:
    """Where the pretrained encoder is not the presets' conv family: its ``kind`` and
    ``soft_matches``, the world-model preset's as the encoder stage trains it, so that the LWM
    policy and BC load its weights into an encoder of the same family ({} for conv)."""
    encoder = demo.results["wm_preset"].get("model", {}).get("encoder", {})
    family = {"kind": encoder.get("kind", "conv"), "soft_matches": bool(encoder.get("soft_matches", False))}
    return {} if family == {"kind": "conv", "soft_matches": False} else family


def policy_stage(demo: Demo) -> None:
    cfg, pretrained = demo.cfg, demo.results["pretrained"]
    demo.results["policy_summary"] = demo.trained("LWM policy", demo.policy_dir, cfg.policy_minutes, lambda: train_policy(from_dict(
        PolicyTrainRun, demo.run_config(cfg.policy_preset, {
            "data": {"labels": str(demo.labels_path), "dataset": str(demo.data_dir)},
            "train": {"out": str(demo.policy_dir), "max_minutes": cfg.policy_minutes, "seed": cfg.seed}},
            cfg.policy_steps, pretrained and {"encoder": {**pretrained_family(demo), "weights": pretrained}}))))


def grpo_stage(demo: Demo) -> None:
    cfg, horizon = demo.cfg, demo.results["horizon"]

    def train() -> dict:
        run = from_dict(GRPORun, demo.run_config(None, {
            "policy": str(demo.policy_dir), "reward_model": str(demo.wm_dir),
            "data": {"dataset": str(demo.data_dir), "gap_max": horizon},
            "train": {"out": str(demo.grpo_dir), "max_steps": cfg.grpo_steps, "max_minutes": cfg.grpo_minutes, "seed": cfg.seed,
                      "lr": cfg.grpo_lr, "batch_size": 8, "warmup_fraction": 0.0, "eval_every": 25, "workers": 1}}))
        return train_grpo(run, pm.true_pe_tracker(str(demo.data_dir), horizon, run.eval.samples))

    demo.results["grpo_summary"] = demo.trained("GRPO", demo.grpo_dir, cfg.grpo_minutes, train)


def bc_stage(demo: Demo) -> None:
    cfg, pretrained = demo.cfg, demo.results["pretrained"]
    demo.results["bc_summary"] = demo.trained("BC", demo.bc_dir, cfg.bc_minutes, lambda: train_bc(from_dict(
        BCTrainRun, demo.run_config(cfg.bc_preset, {
            "data": {"dataset": str(demo.data_dir)},
            "train": {"out": str(demo.bc_dir), "max_minutes": cfg.bc_minutes, "seed": cfg.seed}},
            cfg.bc_steps, pretrained and {"context": {  # BC's (observation, goal) encoder
                "goal_weights": pretrained, **{f"goal_{k}": v for k, v in pretrained_family(demo).items()}}}))))
    demo.results["bc_arrival"] = calibrated_arrival(demo, demo.bc_dir)


def policy_metrics_stage(demo: Demo) -> None:
    rows = {}
    for name, run_dir in (("LWM policy", demo.policy_dir), ("LWM policy + GRPO", demo.grpo_dir), ("BC", demo.bc_dir)):
        path = RunDir(run_dir).eval_file("policy")
        result = json.loads(path.read_text()) if path.is_file() else pm.run_eval_policy(
            pm.EvalPolicyConfig(checkpoint=str(run_dir), dataset=str(demo.data_dir), horizon=demo.results["horizon"], seed=demo.cfg.seed))
        rows[name] = result["metrics"]
    demo.results["policy_table"] = pm.TABLE_HEADER + "\n" + "\n".join(pm.markdown_row(n, m) for n, m in rows.items())
    print(demo.results["policy_table"])


#: the vision-free floor's row: the blind robot, its bumper reflex, and a stop rule without vision
FLOOR = "blind + reflex"


def nav_rows(demo: Demo) -> dict[str, str]:
    """The demo benchmark's rows (name → navigator spec), every learned one with the bumper
    reflex: oracle; the three learned navigators; the planner with goal search; the
    vision-free floor (straight ahead, STOP after the median episode's shortest path of
    odometry); the no-vision ablation of each learned navigator (its camera replaced by a
    fixed grey image)."""
    learned = {"LWM policy + GRPO": f"policy:{demo.grpo_dir}", "LWM planner": f"planner:{demo.wm_dir}", "BC": f"bc:{demo.bc_dir}"}
    return {
        "oracle": "oracle",
        **{f"{name} + reflex": f"reflex:{spec}" for name, spec in learned.items()},
        "LWM planner + search + reflex": f"reflex:search:planner:{demo.wm_dir}",
        FLOOR: "reflex:ahead:stop_m=median",
        **{f"{name} (no vision)": f"reflex:blindfold:{spec}" for name, spec in learned.items()},
    }


def navigation_stage(demo: Demo) -> None:
    cfg, gen, nav_json = demo.cfg, demo.results["generator"], demo.nav_dir / "nav.json"
    nav_cfg = EvalNavConfig(
        navigators=[f"{name}={spec}" for name, spec in nav_rows(demo).items()], floor=FLOOR, worlds=cfg.nav_worlds,
        out=str(demo.nav_dir), workers=cfg.nav_workers,
        episodes=EpisodeConfig(count=cfg.nav_episodes, seed=cfg.seed, robot_radius_m=gen.robot_radius_m),
        camera=CameraConfig(image_size=int(gen.image_size[0]), height_m=gen.camera_height_m, fov_deg=gen.fov_deg),
        success=SuccessConfig(max_steps=cfg.nav_max_steps))
    if nav_json.is_file():
        nav = json.loads(nav_json.read_text())
        print(f"{nav_json}: evaluated already, skipped")
    else:
        nav = eval_nav(nav_cfg)
    demo.results["nav"] = nav
    demo.results["nav_table"] = nav_markdown(nav["metrics"], floor=FLOOR if FLOOR in nav["metrics"] else "")
    demo.results["nav_length_lines"] = nav_tables(nav_cfg, nav)


def cap_lines(training: dict[str, tuple[dict, float]], steps_only: bool) -> list[str]:
    """The report's opening lines: which training stages their wall-time cap stopped, and how far they got."""
    capped = [(name, s, minutes) for name, (s, minutes) in training.items() if s.get("stopped_early")]
    if capped:
        return ["**Wall-time caps reached**: " + "; ".join(
            f"{name} stopped at its {minutes:g}-min cap after {s['steps']} of {s['total_steps']} steps "
            f"({100 * s['steps'] / s['total_steps']:.0f} %)" for name, s, minutes in capped)
            + ". Their numbers depend on this machine's speed and load; `lwmnav demo --steps-only` runs every stage to its "
            "step count, for results comparable across machines.", ""]
    if steps_only:
        return ["Every training stage ran to its step count (`--steps-only`: no wall-time caps).", ""]
    return ["No training stage reached its wall-time cap: every one ran to its step count.", ""]


def report_stage(demo: Demo) -> None:
    cfg, r = demo.cfg, demo.results
    report, splits, generation, gen = r["check"], r["splits"], r["generation"], r["generator"]
    encoder_summary, wm_summary, label_summary = r["encoder_summary"], r["wm_summary"], r["label_summary"]
    policy_summary, grpo_summary, bc_summary = r["policy_summary"], r["grpo_summary"], r["bc_summary"]
    q = label_summary["quality"]
    grpo_eval = grpo_summary.get("eval", [])
    nav_cfg = from_dict(EvalNavConfig, r["nav"]["config"])  # a nav.json of an older run has the flat fields
    nav_lines = [
        "## Closed-loop navigation in held-out worlds",
        "",
        f"The benchmark's rules: an episode ends at the navigator's first STOP and succeeds when the robot then stands within "
        f"{nav_cfg.success.stop_radius_m:g} m of the goal (Habitat's ImageNav), or fails after {nav_cfg.success.max_steps} control steps; "
        + ("no sliding: a motion into an obstacle ends at the contact. " if not nav_cfg.controller.slide_on_contact else "the robot slides along obstacles. ")
        + f"Reach is the paper's rule (within {nav_cfg.success.reach_radius_m:g} m at any moment). Episodes' shortest paths span "
        f"{nav_cfg.episodes.min_m:g}–{nav_cfg.episodes.max_m:g} m.",
        "",
        r["nav_table"],
        "",
        f"Rows `+ reflex` have the robot's bumper reflex (`lwmnav.navigate.reflex`): after a control step that ends with the "
        f"bumper pressed, one answer turns {ESCAPE_DEG:g}° off the touching side, towards where the navigator wanted to go, and "
        f"drives {ESCAPE_M:g} m. `{FLOOR}` is the vision-free floor: it drives straight ahead, only the reflex turns it, and it "
        "says STOP once its odometry has driven the median episode's shortest path; every learned row is compared against it. "
        "Rows `(no vision)` are the same learned navigators with the camera image replaced by a fixed grey image (the goal image "
        "stays): what a row gets beyond them it gets from what it sees. `+ search` turns in place in steps of the camera's "
        "field of view at the start (and when its reading stops improving), scores the goal at each heading with the "
        "planner's own world model and heads for the best one (`lwmnav.navigate.search`). Arrival decisions: the planner "
        "stops on its world model's compatibility of standing still, BC on its distance head (both thresholds calibrated on "
        "the test split's pairs, `lwmnav calibrate arrival`), the LWM policy on its STOP token.",
        "",
        *r["nav_length_lines"],
        *[f"![episode {k}]({demo.nav_dir.name}/{p})" for k, p in enumerate(r["nav"].get("maps", []))],
        "",
    ]
    lines = [
        "# lwmnav demo report",
        "",
        *cap_lines(demo.training, cfg.steps_only),
        f"Config: `{json.dumps(to_dict(cfg))}`",
        "",
        *nav_lines,
        "## Dataset",
        "",
        f"`{demo.data_dir}`: {report.trajectories} trajectories, {report.keyframes} keyframes, {report.path_length_m:.0f} m of travel, "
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
        + f"`{demo.wm_dir}` ({Path(cfg.wm_preset).name}): {wm_summary['steps']} steps, {wm_summary['seconds'] / 60:.1f} min, "
        f"{wm_summary['samples_per_second']:.1f} samples/s.",
        "",
        r["wm_table"],
        "",
        "## Pseudo-labels of half B",
        "",
        f"{label_summary['pairs']} (observation, goal) pairs of half B (gap {label_summary['gap_min']}–{label_summary['gap_max']} keyframes) "
        f"labelled by the world model in {label_summary['seconds']:.0f} s, {label_summary['label_steps']['mean']:.1f} steps per label. "
        f"Label quality against half B's true poses (read by the evaluation only): PE {q['pe']:.3f} m (median {q['pe_median']:.3f}), "
        f"OE {q['oe'] * DEG:.1f}°."
        + (f" {q['stop_labels']} labels are STOP (the world model's arrival rule placed the goal within 1 m); "
           f"{100 * q['stop_precision']:.0f} % of them are within 1 m of the true goal." if q.get("stop_labels") else ""),
        "",
        "## Policies on the test samples",
        "",
        f"LWM policy: {policy_summary['steps']} steps on the pseudo-labels ({policy_summary['seconds'] / 60:.1f} min). "
        f"GRPO: {grpo_summary['steps']} steps ({grpo_summary['seconds'] / 60:.1f} min), reward model `{demo.wm_dir}`. "
        f"BC: {bc_summary['steps']} steps on half A's true actions ({bc_summary['seconds'] / 60:.1f} min).",
        "",
        r["policy_table"],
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
    finish_report(demo, lines, "compatibility surface, candidates, plans, training curves, episode maps", "demo")


def finish_report(demo: Demo, lines: list[str], figures_hold: str, label: str) -> Path:
    """The end of a demo's report, for ``lwmnav demo`` and ``demo --pretrained`` alike: the wall
    time per stage, the figures' report, ``report.md`` and ``summary.json``, and the tables on
    stdout. ``figures_hold`` says what the figures show."""
    out, r = demo.out, demo.results
    lines = [*lines,
             "## Wall time per stage",
             "",
             "| stage | seconds |",
             "|---|---|",
             *[f"| {k} | {v:.0f} |" for k, v in demo.timings.items()],
             f"| total | {sum(demo.timings.values()):.0f} |"]
    figures = build_run_report(RunReportConfig(run=str(out)))
    lines += ["", f"Figures ({figures_hold}): "
              f"`{Path(figures['markdown']).relative_to(out)}` and its self-contained copy `{Path(figures['html']).relative_to(out)}`."]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    write_summary(demo)
    print("\n" + r["wm_table"] + "\n\n" + r["policy_table"] + "\n\n" + r["nav_table"])
    print(f"\nreport: {path} ({label} took {(time.perf_counter() - demo.start) / 60:.1f} min)")
    r["report"] = path
    return path


def write_summary(demo: Demo) -> Path:
    """summary.json beside report.md: the numbers the README's results table is made from
    (``docs/make_readme_results.py``), with the commit, command and wall time that gave them."""
    r, nav = demo.results, demo.results["nav"]
    flags = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in to_dict(demo.cfg).items() if v != getattr(DemoConfig(), k))
    summary = {
        "commit": demo.commit, "command": f"lwmnav demo {flags}".strip(), "seed": demo.cfg.seed,
        "wall_time_s": sum(demo.timings.values()),
        "world_model": {k: r["wm_metrics"].get(k) for k in ("pe", "oe", "acc3", "acc5", "pe_prior", "pe_shuffled")},
        "nav": {"floor": FLOOR if FLOOR in nav["metrics"] else "", "episodes": len(nav.get("episodes", [])),
                "metrics": nav["metrics"], "sr_by_length": nav.get("sr_by_length", {}), "by_shape": nav.get("by_shape", {})},
    }
    path = demo.out / "summary.json"
    atomic_write_json(path, summary)
    return path


#: (title, key of the wall-time table, stage)
Stage = tuple[str, str, Callable[[Demo], None]]

# The demo, top to bottom (``--pretrained`` runs lwmnav.pretrained.demo.PRETRAINED_STAGES).
STAGES: list[Stage] = [
    ("simulator dataset", "dataset", dataset_stage),
    ("data check and split", "check", check_stage),
    ("encoder pretraining (train encoder)", "encoder", encoder_stage),
    ("world model (train wm)", "world_model", world_model_stage),
    ("planning metrics (eval wm)", "eval_wm", planning_metrics_stage),
    ("pseudo-labels of half B (label)", "label", label_stage),
    ("LWM policy (train policy)", "policy", policy_stage),
    ("GRPO in the world model (train grpo)", "grpo", grpo_stage),
    ("BC baseline (train bc)", "bc", bc_stage),
    ("policy metrics (eval policy)", "eval_policy", policy_metrics_stage),
    ("closed-loop navigation (eval nav)", "eval_nav", navigation_stage),
    ("report", "report", report_stage),
]


def run_demo(cfg: DemoConfig, stages: list[Stage] = STAGES) -> Path:
    """Run ``stages`` (default: the demo's) on one :class:`Demo`; → its report."""
    if cfg.pretrained and stages is STAGES:
        raise ConfigError("`pretrained` runs the shipped models' stages: lwmnav.pretrained.demo.run_pretrained_demo "
                          "(what `lwmnav demo --pretrained` runs)")
    demo = Demo(cfg)
    for k, (title, key, stage) in enumerate(stages, 1):
        print(f"\n[{k}/{len(stages)}] {title}  (demo at {(time.perf_counter() - demo.start) / 60:.1f} min)", flush=True)
        started = time.perf_counter()
        stage(demo)
        demo.timings[key] = time.perf_counter() - started
    return demo.results["report"]
