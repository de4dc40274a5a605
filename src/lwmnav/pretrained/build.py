"""Build the shipped models (:mod:`lwmnav.pretrained`) from the demo's run folders.

``python -m lwmnav.pretrained.build --demo runs/demo --nomad runs/nomad`` writes one folder
per model beside this file: the files its readers need copied from the run (checkpoints,
TensorBoard logs and eval outputs left behind), run-folder paths of this machine written
relative (``runs/demo/…``), the weights stored as float16, then ``recipe.yaml``,
``metrics.json`` and ``manifest.json``. It measures what it records:

* float16 against float32 on the same test-frame pairs: the planner's selection scores (max
  and median |Δ|, the same plan (i*, j*), the plan's goal-pose shift), each policy's
  waypoints and goal estimate, the arrival signals (still compatibility, distance head);
* ``eval wm`` / ``eval policy`` of the shipped (float16) weights on the demo dataset's test
  samples, beside the float32 run's own eval files.

The benchmark rows are read, not run: the demo's models' from the demo's ``summary.json``,
NoMaD's from ``NOMAD/nav/nav.json`` when its run folder has one (:func:`nomad_nav`: NoMaD is not
in the demo's benchmark, so its row is an ``eval nav`` of its own on the demo's benchmark).

Why float16: the five models are 52 MB in float32 (NoMaD's U-Net alone 27 MB), over the
30 MB budget of issue #37; readers load the float16 tensors into the float32 model
(``load_state_dict`` casts), so nothing downstream changes.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from safetensors.torch import load_file, save_file

from lwmnav.arrival import read_rule
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import prepare_image
from lwmnav.data.trajectory import read_manifest
from lwmnav.deploy.export import exportable, parity_pairs, plan_agreement
from lwmnav.eval.policy_metrics import EvalPolicyConfig, run_eval_policy
from lwmnav.eval.wm_metrics import EvalWMConfig, run_eval_wm
from lwmnav.io import atomic_path, atomic_write_json, atomic_write_text
from lwmnav.machine import head_commit
from lwmnav.models.registry import load_model, load_policy_model
from lwmnav.pretrained import METRICS_FILE, RECIPE_FILE, SHIPPED_DIR, forget_verified, verify, write_manifest
from lwmnav.runs import RunDir

FLOAT16_MAX = float(np.finfo(np.float16).max)

#: name → (run folder under --demo or --nomad, what it is, the files its readers need, the weights among them)
MODELS: dict[str, dict[str, Any]] = {
    "sim-encoder": {"source": ("demo", "encoder"), "model": "pose-pretrained encoder ({family}, 64 px, early-fused observation + goal) "
                    "with its relative-pose head",
                    "files": ["config.yaml", "encoder.yaml", "encoder.safetensors", "model.safetensors", "summary.json"],
                    "weights": ["encoder.safetensors", "model.safetensors"]},
    "sim-lwm": {"source": ("demo", "wm"), "model": "LWM world model ({preset}: {family} encoder, 16-step horizon) with its event head and "
                "arrival rule",
                "files": ["config.yaml", "world_model.yaml", "model.safetensors", "candidates.safetensors", "tokenizer.safetensors",
                          "vocabulary.json", "arrival.json", "summary.json"],
                "weights": ["model.safetensors"]},
    "sim-lwm-policy": {"source": ("demo", "policy-grpo"), "model": "LWM token policy after GRPO in the world model (STOP token)",
                       "files": ["config.yaml", "policy.yaml", "model.safetensors", "summary.json", "eval_history.json"],
                       "weights": ["model.safetensors"]},
    "sim-bc": {"source": ("demo", "bc"), "model": "BC baseline (GNM-like, 8 waypoints) with its distance head's arrival rule",
               "files": ["config.yaml", "baseline.yaml", "model.safetensors", "arrival.json", "summary.json"], "weights": ["model.safetensors"]},
    "sim-nomad": {"source": ("nomad", ""), "model": "NoMaD baseline (goal-masked diffusion policy, 8 waypoints) with its distance head's arrival rule",
                  "files": ["config.yaml", "baseline.yaml", "model.safetensors", "arrival.json", "summary.json"], "weights": ["model.safetensors"]},
}

#: the benchmark rows of each model, from the demo it comes from (200 episodes, held-out worlds 0–9)
NAV_ROWS = {
    "sim-lwm": ["LWM planner + reflex", "LWM planner + search + reflex", "LWM planner (no vision)"],
    "sim-lwm-policy": ["LWM policy + GRPO + reflex", "LWM policy + GRPO (no vision)"],
    "sim-bc": ["BC + reflex", "BC (no vision)"],
}

#: how each demo model was trained: the stage, filled in from the demo's own config (demo_config)
DEMO_STAGES = {
    "sim-encoder": "encoder pretraining (train encoder, {encoder_preset}{encoder_steps_flag} with the world model's encoder architecture, {family}, in_chans 6)",
    "sim-lwm": "world model (train wm, {wm_preset}, --wm-steps {wm_steps}, encoder from sim-encoder), then planning metrics (eval wm) "
               "and lwmnav calibrate arrival on the test split",
    "sim-lwm-policy": "STOP pseudo-labels of {label_pairs} half-B pairs by sim-lwm (label), LWM policy (train policy, {policy_preset}, "
                      "{policy_steps} steps, encoder from sim-encoder), then GRPO in sim-lwm (train grpo: {grpo_steps} steps of 8 pairs x 8 "
                      "sequences, lr {grpo_lr}); this folder is the policy after GRPO",
    "sim-bc": "BC baseline (train bc, {bc_preset}, its goal encoder from sim-encoder), then lwmnav calibrate arrival on the test split",
}
#: NoMaD's own run: the command that trained and calibrated it, filled in from its config.yaml (nomad_facts)
NOMAD_COMMAND = ("lwmnav train nomad --config configs/policy/nomad-tiny.yaml --data.dataset {dataset} --data.mirror {mirror:g} "
                 "--model.context.goal-weights {goal_weights} --model.context.goal-kind {goal_kind} --model.context.goal-soft-matches "
                 "{goal_soft_matches} --train.out {out} --train.max-steps {max_steps} --train.max-minutes {max_minutes:g} --train.seed {seed} "
                 "--train.checkpoint-every {checkpoint_every}; then lwmnav calibrate arrival --run {out} --dataset {arrival_dataset}")
NOMAD_STAGE = ("NoMaD on the demo's dataset (half A's true actions), its goal encoder from sim-encoder as BC's ({family}); mirror "
               "{mirror:g} as BC and the LWM models")


def demo_data(data: Path) -> str:
    """What the demo's dataset is, read from its manifest and split lists (named runs/demo/data,
    as every shipped file names the demo's folders)."""
    manifest = read_manifest(data)
    if manifest is None:
        raise FileNotFoundError(f"{data}: no dataset manifest (lwmnav_dataset.yaml); the build describes the demo's data from it")
    splits = NavDataset(data).splits
    split = (f"split by trajectory (seed {manifest.split_seed}): test {len(splits.test)}, half A {len(splits.train_a)}, "
             f"half B {len(splits.train_b)}")
    gen = manifest.extra.get("generator")
    if not gen:
        return f"runs/demo/data: {manifest.source} dataset, {manifest.image_size[0]} px; {split}"
    worlds = "held-out" if gen["held_out"] else "training"
    return (f"runs/demo/data: `lwmnav sim generate` as the demo runs it (seed {gen['seed']}): {gen['worlds']} {worlds} worlds x "
            f"{gen['trajectories']} trajectories x {gen['length_m']:g} m, {gen['image_size'][0]} px, keyframes every "
            f"{gen['keyframe_spacing_m']:g} m; {split}")


RESUME = {
    "demo": "Every stage checkpoints and resumes (the demo continues an interrupted run stage by stage, a training stage from its "
            "checkpoint), each stage to its step count (--steps-only). The wall time is the stage's own, as its summary.json "
            "measured it; the commit is the one the stage's own summary.json records (the code its training ran; "
            "demo_commit, when it differs, is the one checked out when the demo's last sitting started: the report says which "
            "stages an earlier sitting had trained).",
    "nomad": "To its step count; it checkpoints every 200 steps and `--train.resume` continues an interrupted run from there "
             "(training.sittings lists each sitting). The wall time is the trainer's own (summary.json), over every sitting; the "
             "arrival calibration took 1-2 min more.",
}


def demo_config(demo: Path) -> dict[str, Any]:
    """The demo's whole config, as its report.md opens with it (``Config: `{...}` ``)."""
    report = demo / "report.md"
    for line in report.read_text(encoding="utf-8").splitlines() if report.is_file() else []:
        if line.startswith("Config: `") and line.endswith("`"):
            return json.loads(line[len("Config: `"):-1])
    raise FileNotFoundError(f"{report}: no `Config:` line; the build packages a finished demo (its report names its config)")


def encoder_family(encoder: dict[str, Any]) -> str:
    """An encoder config's family in words: conv, correlation, correlation with soft matches."""
    return encoder.get("kind", "conv") + (" with soft matches" if encoder.get("soft_matches") else "")


def demo_facts(demo: Path, demo_summary: dict) -> dict[str, Any]:
    """What every recipe says about the demo, read once: its config, its encoder's family, the
    command and commit its summary.json records, and its dataset."""
    return {"config": demo_config(demo), "family": encoder_family(yaml.safe_load((demo / "encoder" / "encoder.yaml").read_text())),
            "command": demo_summary["command"], "commit": demo_summary["commit"], "data": demo_data(demo / "data")}


def nomad_facts(nomad: Path) -> dict[str, Any]:
    """NoMaD's recipe, read from its own run: the command (from config.yaml and the arrival
    rule's calibration), its goal encoder's family, and the commit its summary.json records."""
    run = RunDir(nomad)
    summary, config = run.summary(), yaml.safe_load((nomad / "config.yaml").read_text())
    if not summary or not summary.get("commit"):
        raise FileNotFoundError(f"{run.summary_file}: no commit recorded (a run trained before runs recorded theirs, or an "
                                "unfinished one); train NoMaD again to ship it")
    rule = read_rule(nomad, "distance_head")
    if rule is None:
        raise FileNotFoundError(f"{nomad / 'arrival.json'}: missing; run lwmnav calibrate arrival --run {nomad} first")
    context, train_cfg = config["model"]["context"], config["train"]
    command = NOMAD_COMMAND.format(dataset=config["data"]["dataset"], mirror=config["data"]["mirror"], out=train_cfg["out"],
                                   goal_weights=context["goal_weights"], goal_kind=context["goal_kind"],
                                   goal_soft_matches=str(context["goal_soft_matches"]).lower(), max_steps=train_cfg["max_steps"],
                                   max_minutes=train_cfg["max_minutes"], seed=train_cfg["seed"],
                                   checkpoint_every=train_cfg["checkpoint_every"], arrival_dataset=rule.calibration["dataset"])
    family = encoder_family({"kind": context["goal_kind"], "soft_matches": context["goal_soft_matches"]})
    return {"command": command, "stage": NOMAD_STAGE.format(family=family, mirror=config["data"]["mirror"]), "commit": summary["commit"]}


def training_of(name: str, facts: dict[str, Any]) -> dict[str, Any]:
    """The recipe's training block: the demo's command, stage and commit, or NoMaD's own (facts["nomad"])."""
    if name == "sim-nomad":
        return dict(facts["nomad"])
    config = facts["config"]
    # demos before --encoder-steps ran the preset's own steps
    steps_flag = f", --encoder-steps {config['encoder_steps']}" if config.get("encoder_steps") else ""
    return {"command": facts["command"], "stage": DEMO_STAGES[name].format(family=facts["family"], encoder_steps_flag=steps_flag, **config),
            "commit": facts["commit"]}


def model_description(name: str, facts: dict[str, Any]) -> str:
    return MODELS[name]["model"].format(family=facts["family"], preset=Path(facts["config"]["wm_preset"]).stem)


def _relative_paths(text: str, sources: dict[str, Path]) -> str:
    """Run-folder paths of the machine that trained, written as the demo names them (runs/demo/…)."""
    for name, folder in sources.items():
        text = text.replace(str(folder.resolve()), f"runs/{name}")
    return text


def store_float16(src: Path, dst: Path) -> dict[str, int]:
    """The float32 tensors of ``src`` as float16 in ``dst`` (others as they are); refuses a
    tensor beyond float16's range, which would become infinite."""
    tensors = load_file(str(src))
    out, counts = {}, {"float16": 0, "kept": 0}
    for key, t in tensors.items():
        if t.dtype == torch.float32:
            if t.numel() and float(t.abs().max()) > FLOAT16_MAX:
                raise ValueError(f"{src}: tensor {key} exceeds float16's range ({float(t.abs().max()):.3g})")
            out[key], counts["float16"] = t.half().contiguous(), counts["float16"] + 1
        else:
            out[key], counts["kept"] = t.contiguous(), counts["kept"] + 1
    with atomic_path(dst) as tmp:
        save_file(out, str(tmp), metadata={"lwmnav_storage": "float16 of the float32 weights; loaded back into float32"})
    return counts


# ---------------------------------------------------------------------------------------
# Parity: float16 storage against the float32 run


def _prepared(pairs, size: int, crop):
    return [(prepare_image(o, size, crop)[None], prepare_image(g, size, crop)[None]) for o, g in pairs]


@torch.no_grad()
def planner_parity(src: Path, dst: Path, pairs) -> dict[str, Any]:
    want_exp, got_exp = exportable(src), exportable(dst)
    want = [want_exp.reference(o, g) for o, g in pairs]
    got = [got_exp.reference(o, g) for o, g in pairs]
    agreement = plan_agreement(got, want, want_exp.info.candidates)
    a_model, b_model = load_model(src, "world_model"), load_model(dst, "world_model")
    prep = _prepared(pairs, a_model.image_size, RunDir(src).crop_aspect)
    still = max(float((a_model.still_distance(o, g) - b_model.still_distance(o, g)).abs().max()) for o, g in prep)
    a = agreement
    return {**agreement, "still_compatibility_max_abs_diff": still,
            "summary": f"selection scores |Δ| max {a['max_abs_diff']:.2g}, median {a['median_abs_diff']:.2g}; the same plan (i*, j*) on "
                       f"{a['argmax_agree']} of {a['pairs']} pairs, goal pose moved {a['goal_shift_m_mean']:.3f} m on average "
                       f"({a['goal_shift_m_max']:.3f} m at most); still compatibility |Δ| max {still:.2g}"}


@torch.no_grad()
def policy_parity(src: Path, dst: Path, pairs, seed: int) -> dict[str, Any]:
    a_model, b_model = load_policy_model(src), load_policy_model(dst)
    prep = _prepared(pairs, int(a_model.image_size), RunDir(src).crop_aspect)
    rng = np.random.default_rng(seed)
    shape = getattr(a_model, "noise_shape", None)
    final, waypoints, same_length, distance = [], [], 0, []
    for o, g in prep:
        kwargs = {"noise": torch.from_numpy(rng.standard_normal(tuple(shape), dtype=np.float32))[None]} if shape is not None else {}
        a, b = a_model.predict(o, g, **kwargs), b_model.predict(o, g, **kwargs)
        final.append(float(torch.linalg.norm(a.final()[0, :2] - b.final()[0, :2])))
        if int(a.lengths[0]) == int(b.lengths[0]):
            same_length += 1
            n = max(1, int(a.lengths[0]))
            waypoints.append(float(torch.linalg.norm(a.waypoints[0, :n, :2] - b.waypoints[0, :n, :2], dim=-1).max()))
        if hasattr(a_model, "predict_distance"):
            distance.append(float((a_model.predict_distance(o, g) - b_model.predict_distance(o, g)).abs().max()))
    out = {"pairs": len(prep), "final_xy_shift_m_max": max(final), "final_xy_shift_m_mean": float(np.mean(final)),
           "same_length": same_length, "waypoint_xy_shift_m_max": max(waypoints, default=float("nan"))}
    text = (f"goal estimate (final waypoint) moved {out['final_xy_shift_m_mean']:.2g} m on average, {out['final_xy_shift_m_max']:.2g} m "
            f"at most; waypoints moved ≤ {out['waypoint_xy_shift_m_max']:.2g} m on the {same_length} of {len(prep)} pairs with "
            "as many waypoints")
    if shape is not None:
        out["noise"] = f"the same standard-normal noise on both sides (np.random.default_rng({seed}))"
        text += " (the same diffusion noise on both sides)"
    if distance:
        out["distance_head_max_abs_diff"] = max(distance)
        text += f"; distance head |Δ| max {max(distance):.2g} keyframes"
    out["summary"] = text
    return out


# ---------------------------------------------------------------------------------------
# Metrics


def _eval_wm(run: Path, dataset: str, out: Path, use_saved: bool) -> dict:
    """``eval wm`` of ``run`` (into ``out``, not the run folder), or the run's own eval_wm.json with ``use_saved``."""
    saved = run / "eval_wm.json"
    if use_saved and saved.is_file():
        return json.loads(saved.read_text())
    return run_eval_wm(EvalWMConfig(checkpoint=str(run), dataset=dataset, seed=0, out=str(out)))


def _eval_policy(run: Path, dataset: str, out: Path, use_saved: bool) -> dict:
    """``eval policy`` of ``run`` (into ``out``), or the run's own eval_policy.json with ``use_saved``."""
    saved = run / "eval_policy.json"
    if use_saved and saved.is_file():
        return json.loads(saved.read_text())
    return run_eval_policy(EvalPolicyConfig(checkpoint=str(run), dataset=dataset, horizon=16, seed=0, out=str(out)))


WM_KEYS = ("pe", "pe_median", "oe", "acc3", "acc5", "pe_prior", "pe_shuffled", "samples")
POLICY_KEYS = ("pe", "pe_median", "oe", "samples")


def _pick(metrics: dict, keys) -> dict:
    return {k: metrics[k] for k in keys if k in metrics}


#: where a run folder keeps its eval nav result (the demo's benchmark; NoMaD's own row)
NAV_JSON = Path("nav") / "nav.json"
NOMAD_ROW = "NoMaD + reflex"


#: what makes two eval nav runs the same benchmark: the episodes, the rules, the worlds, the robot
BENCHMARK_KEYS = ("episodes", "camera", "controller", "success", "route", "worlds", "first_world", "held_out", "world", "precision")


def nomad_nav(nomad: Path, demo: Path) -> dict[str, Any] | None:
    """NoMaD's benchmark row from its run folder's ``nav/nav.json`` (None without one): an
    ``eval nav`` whose row ``NoMaD + reflex`` is this run (or its shipped folder), on the same
    benchmark as the demo's own (``DEMO/nav/nav.json``: the same episodes, rules and worlds).
    Anything else is refused: a row on other episodes would not compare with the demo's rows."""
    from lwmnav.eval.benchmark import read_nav_json
    from lwmnav.navigate.specs import split_name

    file = nomad / NAV_JSON
    if not file.is_file():
        return None
    nav = read_nav_json(file)
    specs = dict(split_name(spec) for spec in nav["config"]["navigators"])
    if NOMAD_ROW not in nav["metrics"] or NOMAD_ROW not in specs:
        raise ValueError(f"{file}: no row {NOMAD_ROW!r} (eval nav --navigators '{NOMAD_ROW}=reflex:nomad:RUN:seed=0')")
    demo_file = demo / NAV_JSON
    if not demo_file.is_file():
        raise FileNotFoundError(f"{demo_file}: missing; NoMaD's row ({file}) is checked against the demo's benchmark")
    demo_config = read_nav_json(demo_file)["config"]
    differ = [key for key in BENCHMARK_KEYS if nav["config"].get(key) != demo_config.get(key)]
    if differ:
        raise ValueError(f"{file}: not the demo's benchmark ({demo_file}): {', '.join(differ)} differ")
    spec = specs[NOMAD_ROW]
    shipped = "pretrained/sim-nomad" in spec or "pretrained:sim-nomad" in spec
    episodes = demo_config["episodes"]
    return {"on": f"the benchmark of the demo the set comes from ({episodes['count']} episodes in held-out worlds 0-{demo_config['worlds'] - 1}, "
                  f"episode seed {episodes['seed']}), NoMaD's own eval nav: `{spec}`",
            "weights": "these float16-stored weights" if shipped else "the float32 run these were stored from",
            "rows": {NOMAD_ROW: _pick(nav["metrics"][NOMAD_ROW], ("sr", "spl", "episodes", "stop_precision", "early_stop_rate"))}}


def metrics_of(name: str, src: Path, dst: Path, dataset: str, scratch: Path, demo: Path, demo_summary: dict,
               parity: dict) -> dict[str, Any]:
    on = "the demo dataset's test samples (13 trajectories of the 32 training worlds, not trained on)"
    metrics: dict[str, Any] = {}
    if name == "sim-lwm":
        shipped = _eval_wm(dst, dataset, scratch / name / "eval_wm.json", use_saved=False)
        source = _eval_wm(src, dataset, scratch / f"{name}-float32" / "eval_wm.json", use_saved=True)
        metrics["eval_wm"] = {"on": on, "weights": "these float16-stored weights", "metrics": _pick(shipped["metrics"], WM_KEYS),
                              "float32": _pick(source["metrics"], WM_KEYS)}
    else:
        shipped = _eval_policy(dst, dataset, scratch / name / "eval_policy.json", use_saved=False)
        source = _eval_policy(src, dataset, scratch / f"{name}-float32" / "eval_policy.json", use_saved=True)
        block = {"on": on, "weights": "these float16-stored weights", "metrics": _pick(shipped["metrics"], POLICY_KEYS),
                 "float32": _pick(source["metrics"], POLICY_KEYS)}
        if name == "sim-encoder":
            m = shipped["metrics"]
            metrics["pose"] = {"on": on, "summary": f"the relative-pose head's goal estimate (`policy:pretrained/sim-encoder`): PE "
                               f"{m['pe']:.3f} m, OE {m['oe'] * 57.29578:.1f}° (float32: PE {source['metrics']['pe']:.3f} m)",
                               "metrics": block["metrics"], "float32": block["float32"]}
        else:
            metrics["eval_policy"] = block
    rule = read_rule(dst, "still_compatibility" if name == "sim-lwm" else "distance_head") if name in ("sim-lwm", "sim-bc", "sim-nomad") else None
    if rule is not None:
        c = rule.calibration
        metrics["arrival"] = {"signal": rule.signal, "threshold": rule.threshold, "on": f"{c['pairs']} pairs of the demo dataset's test "
                              "split, float32 weights (lwmnav calibrate arrival)", "precision": c["precision"], "recall": c["recall"],
                              "auroc": c["auroc"], "radius_m": c["radius_m"]}
    if name in NAV_ROWS:
        rows = demo_summary["nav"]["metrics"]
        metrics["nav"] = {"on": f"the benchmark of the demo they come from (`{demo_summary['command']}`: {demo_summary['nav']['episodes']} "
                          f"episodes in held-out worlds 0-9, commit {demo_summary['commit']})", "weights": "the float32 run these were stored from",
                          "rows": {row: _pick(rows[row], ("sr", "spl", "episodes", "stop_precision", "early_stop_rate"))
                                   for row in NAV_ROWS[name] if row in rows},
                          "floor": {demo_summary["nav"]["floor"]: _pick(rows[demo_summary["nav"]["floor"]], ("sr", "spl", "episodes"))}}
    if name == "sim-nomad" and (row := nomad_nav(src, demo)) is not None:
        metrics["nav"] = row
    metrics["float16_parity"] = parity
    return metrics


def run_seed(run: Path) -> int:
    """The training seed the run's own config.yaml records (a shipped model may come from another
    seed than the demo's, e.g. a world model of a longer recipe's seed 1); 0 when it records none."""
    config = run / "config.yaml"
    saved = yaml.safe_load(config.read_text()) if config.is_file() else None
    return int(((saved or {}).get("train") or {}).get("seed", 0))


def trained_seconds(summary: dict[str, Any]) -> float:
    """The run's training time over every sitting whose time is recorded (a resumed run's own
    ``seconds`` are its last sitting's)."""
    sittings = summary.get("sittings")
    if sittings:
        return sum(s["seconds"] for s in sittings if s.get("seconds") is not None)
    return summary.get("seconds") or 0.0


def machine_of(summary: dict[str, Any]) -> str:
    """The machine line of a recipe: the torch threads each sitting trained on, where recorded."""
    speed = "its speed varies about 2x with the load, the day and the CPU type: wall times are indicative"
    sittings = summary.get("sittings")
    if not sittings:
        return f"2-core CPU, torch's default threads (both cores; {speed})"
    parts = []
    for s in sittings:
        took = f"{s['seconds'] / 60:.1f} min" if s.get("seconds") is not None else "time not recorded"
        threads = f", {s['torch_threads']} torch thread{'s' if s['torch_threads'] != 1 else ''}" if "torch_threads" in s else ""
        cpu = f", {s['cpu']}" if s.get("cpu") else ""
        parts.append(f"steps {s['first_step']}-{s['last_step']}: {took}{threads}{cpu}")
    return f"2-core CPU, {len(sittings)} sitting{'s' if len(sittings) != 1 else ''} ({'; '.join(parts)}; {speed})"


def recipe_of(name: str, src: Path, counts: dict, commit: str, facts: dict[str, Any], packaged: str,
              made_by: str | None = None) -> dict[str, Any]:
    summary = RunDir(src).summary() or {}
    training = training_of(name, facts)
    if made_by and name != "sim-nomad":
        # the demo ran only some stages (a recipe that trains several seeds and chooses one): the command to
        # rerun is the recipe's; the demo's, beside it, ran the stages the recipe left to it
        training = {"command": made_by, "demo_command": training["command"], **{k: v for k, v in training.items() if k != "command"}}
    # A stage an earlier sitting trained ran that sitting's code, not the code the demo ended on.
    if summary.get("commit") and summary["commit"] != training["commit"]:
        training = {**training, "commit": summary["commit"], "demo_commit": training["commit"]}
    return {
        "name": name, "model": model_description(name, facts),
        "storage": "float16 (trained in float32; loaded back into float32, parity in metrics.json)",
        "training": {**training, "seed": run_seed(src), "steps": summary.get("steps"), "total_steps": summary.get("total_steps"),
                     "stopped_early": summary.get("stopped_early"), "wall_minutes": round(trained_seconds(summary) / 60, 1),
                     "samples_per_second": summary.get("samples_per_second"),
                     "machine": machine_of(summary), **({"sittings": summary["sittings"]} if "sittings" in summary else {})},
        "data": facts["data"], "config": "config.yaml beside this file: the whole run's settings as training saved them",
        "resume": RESUME[MODELS[name]["source"][0]],
        "packaged": {"command": packaged, "commit": commit,
                     "tensors": counts},
        "honesty": "The demo's own models: one training seed on a CPU budget (a recipe that trains several chooses one in "
                   "training worlds, never on the benchmark's episodes), trained on the embedded simulator only; not tuned "
                   "models. What they reach is in metrics.json, each number with what it was measured on.",
    }


def build(demo: Path, nomad: Path, out: Path, pairs: int, seed: int, only: list[str], made_by: str | None = None) -> list[str]:
    sources = {"demo": demo, "nomad": nomad}
    packaged = f"python -m lwmnav.pretrained.build --demo {demo} --nomad {nomad}" + (f" --only {' '.join(only)}" if only else "")
    dataset = str(demo / "data")
    demo_summary = json.loads((demo / "summary.json").read_text())
    scratch = Path("runs") / "pretrained-build"
    commit = head_commit()
    facts = demo_facts(demo, demo_summary)
    if not only or "sim-nomad" in only:
        facts["nomad"] = nomad_facts(nomad)
    written = []
    for name, spec in MODELS.items():
        if only and name not in only:
            continue
        started = time.perf_counter()
        base, sub = spec["source"]
        src = sources[base] / sub if sub else sources[base]
        dst = out / name
        if dst.exists():
            shutil.rmtree(dst)
        dst.mkdir(parents=True)
        counts: dict[str, int] = {}
        for file in spec["files"]:
            if not (src / file).is_file():
                raise FileNotFoundError(f"{src / file}: missing; {name} needs it")
            if file in spec["weights"]:
                for k, v in store_float16(src / file, dst / file).items():
                    counts[k] = counts.get(k, 0) + v
            elif file.endswith((".yaml", ".json")):
                atomic_write_text(dst / file, _relative_paths((src / file).read_text(encoding="utf-8"), sources))
            else:
                shutil.copyfile(src / file, dst / file)
        test_pairs, inputs = parity_pairs(src, dataset, pairs, seed, 64)
        parity = planner_parity(src, dst, test_pairs) if name == "sim-lwm" else policy_parity(src, dst, test_pairs, seed)
        parity["inputs"] = inputs.replace(dataset, "runs/demo/data")
        metrics = metrics_of(name, src, dst, dataset, scratch, demo, demo_summary, parity)
        atomic_write_json(dst / METRICS_FILE, json.loads(_relative_paths(json.dumps(metrics), sources)))
        atomic_write_text(dst / RECIPE_FILE, yaml.safe_dump(recipe_of(name, src, counts, commit, facts, packaged, made_by), sort_keys=False, allow_unicode=True, width=120))
        write_manifest(dst)
        forget_verified()
        verify(dst)
        size = sum(p.stat().st_size for p in dst.iterdir())
        print(f"{dst}: {size / 1e6:.2f} MB in {time.perf_counter() - started:.0f} s; float16 parity: {parity['summary']}", flush=True)
        written.append(name)
    total = sum(p.stat().st_size for name in MODELS for p in (out / name).glob("*") if (out / name).is_dir())
    print(f"shipped models: {total / 1e6:.2f} MB in {out}")
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lwmnav.pretrained.build", description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", default="runs/demo", help="the demo's run folder (lwmnav demo --steps-only true)")
    parser.add_argument("--nomad", default="runs/nomad", help="the NoMaD run folder (trained and calibrated on the demo's data)")
    parser.add_argument("--out", default=str(SHIPPED_DIR), help="where the model folders are written")
    parser.add_argument("--pairs", type=int, default=64, help="test-frame pairs of the float16 parity check")
    parser.add_argument("--seed", type=int, default=0, help="seed of the parity pairs and NoMaD's noise")
    parser.add_argument("--only", nargs="*", default=[], help="build only these models")
    parser.add_argument("--made-by", default=None,
                        help="the command that made the demo folder's models where the demo ran only some stages (a recipe "
                             "that trains several seeds and chooses one): each demo model's recipe names it, the demo's beside it")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    build(Path(args.demo), Path(args.nomad), Path(args.out), args.pairs, args.seed, args.only, args.made_by)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
