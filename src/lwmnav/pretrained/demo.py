"""`lwmnav demo --pretrained`: the demo's evaluation, benchmark and report on the shipped models.

No training stage runs. The stages: the demo dataset's test split, regenerated alone (``sim
generate --only``: each trajectory is seeded by (seed, world, index) alone, so these are the
13 trajectories the demo tested on, and ``eval wm`` / ``eval policy`` score the same samples
as in the shipped models' ``metrics.json``), with half A, whose poses fit eval wm's prior control → data check → the shipped models, checked
against their manifests → planning metrics → policy metrics → a reduced closed-loop
benchmark (``pretrained_nav_episodes`` episodes per row, fewer rows than the full demo: its
size is said in the report) → report. Every result goes under ``--out`` (default
``runs/demo-pretrained``); like the demo, a stage whose output exists is skipped.
"""

from __future__ import annotations

import json
from pathlib import Path

from lwmnav.config import from_dict, merge, to_dict
from lwmnav.data.dataset import NavDataset, Splits, make_splits
from lwmnav.eval import policy_metrics as pm
from lwmnav.eval.benchmark import CameraConfig, EvalNavConfig, SuccessConfig, eval_nav, nav_tables
from lwmnav.eval.nav_metrics import markdown_table as nav_markdown
from lwmnav.eval.wm_metrics import EvalWMConfig, markdown_table, run_eval_wm
from lwmnav.pipeline import FLOOR, Demo, DemoConfig, Stage, check_stage, finish_report, load_preset, run_demo
from lwmnav.pretrained import SHIPPED_DIR, names, read_entry, verify
from lwmnav.runs import RunDir
from lwmnav.sim.episodes import EpisodeConfig
from lwmnav.sim.generate import GenerateConfig, generate_dataset, trajectory_name

#: row name → (shipped model, navigator kind): the learned rows of the reduced benchmark
LEARNED = {"LWM planner": ("sim-lwm", "planner"), "LWM policy + GRPO": ("sim-lwm-policy", "policy"),
           "BC": ("sim-bc", "bc"), "NoMaD": ("sim-nomad", "nomad")}
#: row name → shipped model of the policy-metrics table
POLICIES = {"LWM policy + GRPO": "sim-lwm-policy", "BC": "sim-bc", "NoMaD": "sim-nomad",
            "pose encoder (its relative-pose estimate)": "sim-encoder"}


def demo_split(gen: GenerateConfig, seed: int) -> Splits:
    """The demo dataset's split: the one ``lwmnav demo`` draws over every trajectory name of
    the preset (``make_splits`` with the demo's seed and test fraction)."""
    every = [trajectory_name(s, t) for s in gen.world_seeds() for t in range(gen.trajectories)]
    return make_splits(every, seed)


def test_split_stage(demo: Demo) -> None:
    base = merge(load_preset(demo.cfg.sim_preset), {"out": str(demo.data_dir), "seed": demo.cfg.seed})
    split = demo_split(from_dict(GenerateConfig, base), demo.cfg.seed)
    # The test split is what is scored; eval wm's prior control (one (i, j) for every sample)
    # is fitted on half A's poses, so half A comes too, and the prior is the demo's own.
    gen = from_dict(GenerateConfig, {**base, "only": split.test + split.train_a})
    demo.results["generator"] = gen
    demo.results["generation"] = generate_dataset(gen)
    ds = NavDataset(demo.data_dir)
    if (ds.splits.test, ds.splits.train_a) != (split.test, split.train_a):
        ds.splits = Splits(train_a=split.train_a, train_b=[], test=split.test)
        ds.write_splits(seed=demo.cfg.seed)


def shipped_stage(demo: Demo) -> None:
    missing = [name for _, (name, _) in LEARNED.items() if name not in names()]
    if missing:
        raise FileNotFoundError(f"{SHIPPED_DIR}: the shipped models {missing} are missing (`lwmnav pretrained` lists what is there)")
    entries = {}
    for name in names():
        verify(SHIPPED_DIR / name, force=True)
        entries[name] = read_entry(name)
        print(f"{name}: {entries[name]['bytes'] / 1e6:.1f} MB, {entries[name]['files']} files checked against its manifest")
    demo.results["shipped"] = entries
    demo.results["horizon"] = RunDir("pretrained/sim-lwm").model_config("world_model")["horizon"]


def _eval_path(demo: Demo, name: str, kind: str) -> Path:
    return demo.out / "eval" / f"{name}_eval_{kind}.json"


def planning_stage(demo: Demo) -> None:
    path = _eval_path(demo, "sim-lwm", "wm")
    result = json.loads(path.read_text()) if path.is_file() else run_eval_wm(
        EvalWMConfig(checkpoint="pretrained/sim-lwm", dataset=str(demo.data_dir), seed=demo.cfg.seed, out=str(path)))
    demo.results["wm_metrics"] = result["metrics"]
    demo.results["wm_table"] = markdown_table(result["metrics"], "LWM (pretrained/sim-lwm)")
    print(demo.results["wm_table"])


def policy_stage(demo: Demo) -> None:
    rows = {}
    for row, name in POLICIES.items():
        path = _eval_path(demo, name, "policy")
        result = json.loads(path.read_text()) if path.is_file() else pm.run_eval_policy(pm.EvalPolicyConfig(
            checkpoint=f"pretrained/{name}", dataset=str(demo.data_dir), horizon=demo.results["horizon"], seed=demo.cfg.seed, out=str(path)))
        rows[f"{row} (pretrained/{name})"] = result["metrics"]
    demo.results["policy_metrics"] = rows
    demo.results["policy_table"] = pm.TABLE_HEADER + "\n" + "\n".join(pm.markdown_row(n, m) for n, m in rows.items())
    print(demo.results["policy_table"])


def nav_rows() -> dict[str, str]:
    """The reduced benchmark's rows: oracle, each shipped navigator with the bumper reflex, the
    vision-free floor (the full demo adds goal search and the no-vision ablations)."""
    return {"oracle": "oracle",
            # NoMaD's noise from seed 0 (as an exported NoMaD's), so its row is the same run after run
            **{f"{row} + reflex": f"reflex:{kind}:pretrained/{name}" + (":seed=0" if kind == "nomad" else "")
               for row, (name, kind) in LEARNED.items()},
            FLOOR: "reflex:ahead:stop_m=median"}


def navigation_stage(demo: Demo) -> None:
    cfg, gen, nav_json = demo.cfg, demo.results["generator"], demo.nav_dir / "nav.json"
    nav_cfg = EvalNavConfig(
        navigators=[f"{name}={spec}" for name, spec in nav_rows().items()], floor=FLOOR, worlds=cfg.nav_worlds,
        out=str(demo.nav_dir), workers=cfg.nav_workers,
        episodes=EpisodeConfig(count=cfg.pretrained_nav_episodes, seed=cfg.seed, robot_radius_m=gen.robot_radius_m),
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


def _recorded_lines(entries: dict) -> list[str]:
    """The shipped models' recorded numbers (metrics.json) beside this run's, for the same samples."""
    lines = ["| model | PE recorded in its metrics.json (these float16 weights) | PE of the float32 run it was stored from |", "|---|---|---|"]
    for name, e in entries.items():
        m = e["metrics"]
        block = m.get("eval_wm") or m.get("eval_policy") or m.get("pose")
        if block:
            lines.append(f"| {name} | PE {block['metrics']['pe']:.3f} m | PE {block['float32']['pe']:.3f} m |")
    return lines


def report_stage(demo: Demo) -> None:
    cfg, r = demo.cfg, demo.results
    splits, gen = r["splits"], r["generator"]
    nav_cfg = from_dict(EvalNavConfig, r["nav"]["config"])
    episodes = len(r["nav"].get("episodes", [])) or cfg.pretrained_nav_episodes
    shipped = r["shipped"]
    lines = [
        "# lwmnav demo report: the shipped models (`lwmnav demo --pretrained`)",
        "",
        "No training ran: every model is a shipped one (`lwmnav pretrained` lists them with their recipes), checked against its "
        "manifest before use. They are the demo's own models (one training seed on a CPU budget) plus NoMaD trained the same way, "
        "stored as float16 and loaded back into float32.",
        "",
        f"Config: `{json.dumps(to_dict(cfg))}`",
        "",
        "## Closed-loop navigation in held-out worlds (reduced)",
        "",
        f"**Reduced benchmark**: {episodes} episodes per row over {nav_cfg.worlds} held-out worlds (the full demo: "
        f"{cfg.nav_episodes}), and the rows below only (the full demo adds goal search and the no-vision ablations). With "
        f"{episodes} episodes an SR is known to about ±{100 * (0.25 / episodes) ** 0.5:.0f} points (one standard error at "
        "SR 50 %): these rows show the shipped navigators run, not how they rank; the demo's 200-episode rows are in each "
        "model's metrics.json. Rules as the demo's: STOP within "
        f"{nav_cfg.success.stop_radius_m:g} m of the goal, at most {nav_cfg.success.max_steps} control steps; `+ reflex`: the "
        f"bumper reflex; `{FLOOR}`: the vision-free floor.",
        "",
        r["nav_table"],
        "",
        *r["nav_length_lines"],
        *[f"![episode {k}]({demo.nav_dir.name}/{p})" for k, p in enumerate(r["nav"].get("maps", []))],
        "",
        "## Test data",
        "",
        f"`{demo.data_dir}`: the demo dataset's test split ({len(splits.test)} trajectories) and half A ({len(splits.train_a)}, "
        f"whose poses fit eval wm's prior control) regenerated alone (`lwmnav sim generate --only …` of {cfg.sim_preset}'s "
        f"{gen.worlds} worlds x {gen.trajectories} trajectories, seed {gen.seed}); trajectories are seeded one by one, so "
        "these are the ones the shipped models were evaluated on. No frame of them is trained on here.",
        "",
        "## World model: planning metrics on the test samples",
        "",
        r["wm_table"],
        "",
        "## Policies on the test samples",
        "",
        r["policy_table"],
        "",
        "The same samples as the shipped models' metrics.json (PE of the goal estimate):",
        "",
        *_recorded_lines(shipped),
        "",
    ]
    finish_report(demo, lines, "episode maps", "demo --pretrained")


PRETRAINED_STAGES: list[Stage] = [
    ("the demo's test split (sim generate --only)", "dataset", test_split_stage),
    ("data check", "check", check_stage),
    ("shipped models (checked against their manifests)", "shipped", shipped_stage),
    ("planning metrics (eval wm)", "eval_wm", planning_stage),
    ("policy metrics (eval policy)", "eval_policy", policy_stage),
    ("closed-loop navigation, reduced (eval nav)", "eval_nav", navigation_stage),
    ("report", "report", report_stage),
]


def run_pretrained_demo(cfg: DemoConfig) -> Path:
    return run_demo(cfg, PRETRAINED_STAGES)


__all__ = ["LEARNED", "POLICIES", "PRETRAINED_STAGES", "demo_split", "nav_rows", "run_pretrained_demo"]
