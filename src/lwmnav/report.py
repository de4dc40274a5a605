"""Figures and tables from saved results (never by re-training).

So far: GRPO runs compared (the paper's Fig. 4): policy PE before and after GRPO for each
initial policy, and the reward, KL and true-PE curves that show whether the reward rose
honestly. The inputs are each run's TensorBoard logs, ``eval_history.json`` and
``eval_policy.json`` files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lwmnav.config import ConfigError, field
from lwmnav.figures import smooth
from lwmnav.io import atomic_path, atomic_write_json, atomic_write_text
from lwmnav.runs import MODEL_CONFIG_FILES, TENSORBOARD_DIR, RunDir
from lwmnav.actions import ActionTokenizer, CandidateSet, future_waypoints
from lwmnav.data.dataset import NavDataset, eval_samples_path, find_eval_samples, goal_pose_in_robot_frame, read_eval_samples
from lwmnav.data.loader import load_image, to_tensor
from lwmnav.figures import PlanPanel, compatibility_grid, plot_candidates, plot_compatibility_surface, plot_curves, plot_plans
from lwmnav.models.registry import load_scorer

DEG = 180 / np.pi


def tensorboard_scalars(run_dir: str | Path, tags: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(steps, values) of each tag found in ``RUN/tb``; tags not logged are left out."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb = RunDir(run_dir).tensorboard_dir
    if not tb.is_dir():
        raise FileNotFoundError(f"{tb}: no TensorBoard logs")
    acc = EventAccumulator(str(tb), size_guidance={"scalars": 0})
    acc.Reload()
    have = set(acc.Tags().get("scalars", []))
    out = {}
    for tag in tags:
        if tag in have:
            events = acc.Scalars(tag)
            steps = np.array([e.step for e in events])
            values = np.array([e.value for e in events])
            # A resumed run logs its steps again: keep the latest value per step.
            _, last = np.unique(steps[::-1], return_index=True)
            keep = len(steps) - 1 - last
            out[tag] = (steps[keep], values[keep])
    return out


def grpo_comparison(runs: dict[str, tuple[str, str]], out_dir: str | Path) -> dict:
    """``runs``: name → (initial policy run, GRPO run), both evaluated with ``eval policy``.

    Writes ``grpo.png`` (PE before/after per initialisation; reward, KL and true PE over
    the steps), ``grpo.md`` and ``grpo.json`` into ``out_dir``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    rows, curves = {}, {}
    for name, (initial, grpo) in runs.items():
        before = _eval_metrics(initial)
        after = _eval_metrics(grpo)
        rows[name] = {"initial": str(initial), "grpo": str(grpo), "pe_before": before["pe"], "pe_after": after["pe"],
                      "oe_before": before["oe"], "oe_after": after["oe"],
                      "pe_change": (after["pe"] - before["pe"]) / before["pe"]}
        scalars = tensorboard_scalars(grpo, ["train/reward", "train/kl"])
        # The bounded-KL and rising-reward checks read the logged values themselves: the mean
        # of the first and of the last three logs (one log is one batch), and the KL's range
        # over the second half of the run.
        for tag, key in (("train/reward", "reward"), ("train/kl", "kl")):
            if tag in scalars:
                steps, values = (np.asarray(v, dtype=float) for v in scalars[tag])
                rows[name][f"{key}_first"] = float(values[:3].mean())
                rows[name][f"{key}_last"] = float(values[-3:].mean())
                half = values[steps >= steps[-1] / 2]
                rows[name][f"{key}_second_half_range"] = [float(half.min()), float(half.max())]
        history_path = RunDir(grpo).eval_history_file
        history = json.loads(history_path.read_text()) if history_path.is_file() else []
        curves[name] = {"scalars": scalars, "history": history}

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    names = list(rows)
    x = np.arange(len(names))
    axes[0].bar(x - 0.2, [rows[n]["pe_before"] for n in names], 0.4, label="before GRPO")
    axes[0].bar(x + 0.2, [rows[n]["pe_after"] for n in names], 0.4, label="after GRPO")
    axes[0].set_xticks(x, names, rotation=15)
    axes[0].set_ylabel("policy PE on the test samples (m)")
    axes[0].legend()
    for name, c in curves.items():
        for ax, tag in ((axes[1], "train/reward"), (axes[2], "train/kl")):
            if tag in c["scalars"]:
                steps, values = c["scalars"][tag]
                line, = ax.plot(steps, smooth(values), label=name)
                ax.plot(steps, values, color=line.get_color(), alpha=0.3, linewidth=0.8, marker=".", markersize=3)
        if c["history"]:
            axes[3].plot([h["step"] for h in c["history"]], [h["true_pe"] for h in c["history"]], marker="o", label=name)
    axes[1].set_title("world-model reward\n(batch mean: logged, faint; trailing mean of 5 logs)", fontsize=10)
    axes[2].set_title("KL to the initial policy, nats/token\n(k3: logged, faint; trailing mean of 5 logs)", fontsize=10)
    axes[3].set_title("true PE on test samples\n(evaluation only)", fontsize=10)
    for ax in axes[1:]:
        ax.set_xlabel("GRPO step")
        ax.legend(fontsize=8)
    fig.tight_layout()
    png = out / "grpo.png"
    png.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)

    lines = ["| initial policy (labels from) | PE before (m) | PE after (m) | change | OE before (°) | OE after (°) | "
             "reward, first → last 3 logs | KL, last 3 logs | KL range, 2nd half |", "|---|---|---|---|---|---|---|---|---|"]
    for n, r in rows.items():
        fmt = lambda key: f"{r[key]:.2f}" if key in r else "—"
        kl_range = "{:.2f}–{:.2f}".format(*r["kl_second_half_range"]) if "kl_second_half_range" in r else "—"
        lines.append(f"| {n} | {r['pe_before']:.3f} | {r['pe_after']:.3f} | {100 * r['pe_change']:+.1f} % | "
                     f"{r['oe_before'] * DEG:.1f} | {r['oe_after'] * DEG:.1f} | {fmt('reward_first')} → {fmt('reward_last')} | "
                     f"{fmt('kl_last')} | {kl_range} |")
    table = "\n".join(lines)
    atomic_write_text(out / "grpo.md", table + "\n\n![GRPO](grpo.png)\n")
    atomic_write_json(out / "grpo.json", rows)
    return {"rows": rows, "table": table, "figure": str(png)}


def _eval_metrics(run_dir: str | Path) -> dict:
    path = RunDir(run_dir).eval_file("policy")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: evaluate the policy first (`lwmnav eval policy --checkpoint {run_dir} ...`)")
    return json.loads(path.read_text())["metrics"]


# ---------------------------------------------------------------------------------------
# Command-line entry

@dataclass
class GRPOReportConfig:
    """`lwmnav report grpo`: PE before/after GRPO per initial policy, and the training curves."""

    runs: list[str] = field(default_factory=list, help="NAME=INITIAL_RUN:GRPO_RUN per initial policy (both evaluated with `eval policy`)")
    out: str = field("", help="output folder (grpo.png, grpo.md, grpo.json)")

    def __post_init__(self) -> None:
        if not self.runs or not self.out:
            raise ConfigError("`runs` and `out` must both be given")
        for spec in self.runs:
            if "=" not in spec or ":" not in spec.split("=", 1)[1]:
                raise ConfigError(f"`runs` entries must read NAME=INITIAL_RUN:GRPO_RUN. Got {spec!r}")

    def parsed(self) -> dict[str, tuple[str, str]]:
        pairs = {}
        for spec in self.runs:
            name, rest = spec.split("=", 1)
            initial, grpo = rest.split(":", 1)
            pairs[name] = (initial, grpo)
        return pairs


# ---------------------------------------------------------------------------------------
# `lwmnav report RUN_DIR`: every table and figure a run folder holds the inputs for


@dataclass
class RunReportConfig:
    """`lwmnav report RUN_DIR`: one Markdown (+ self-contained HTML) report of a run folder."""

    run: str = field("", help="run folder: a demo folder, or any world-model / policy / navigation run")
    out: str = field("", help="output folder (default: RUN/report)")
    plans: int = field(3, help="test samples drawn in the plans figure")
    surface_sample: int = field(0, help="index (in the test sample list) of the compatibility-surface sample")
    grid_points: int = field(29, help="grid points per axis of the compatibility surface")

    def __post_init__(self) -> None:
        if not self.run:
            raise ConfigError("`run` must name a run folder")
        if self.plans < 0 or self.grid_points < 3:
            raise ConfigError(f"need `plans` ≥ 0 and `grid_points` ≥ 3. Got {self.plans}, {self.grid_points}")


TABLE_FILES = ("eval_wm.md", "eval_policy.md", "nav.md", "methods.md", "counterfactuals.md", "losses.md")
CURVE_TAGS = ["train/loss", "train/lr", "train/reward", "train/kl", "eval/true_pe"]


def _world_model_runs(root: Path, out: Path) -> list[Path]:
    found = [p.parent for p in sorted(root.rglob(MODEL_CONFIG_FILES["world_model"][0])) if out not in p.parents]
    return found


def _label(root: Path, path: Path) -> str:
    rel = path.relative_to(root) if path != root else Path(".")
    return str(rel) if str(rel) != "." else root.name


def _world_model_section(root: Path, run: Path, out: Path, cfg: RunReportConfig, problems: list[str]) -> list[str]:
    name = _label(root, run)
    stem = name.replace("/", "_")
    lines = [f"## World model `{name}`", ""]
    run_dir = RunDir(run)
    cand_path = run_dir.candidates_file
    if not cand_path.is_file():
        problems.append(f"{cand_path}: missing, so the candidate-set, surface and plans figures of `{name}` are skipped")
        return lines + [f"*(skipped: {cand_path} is missing)*", ""]
    candidates = CandidateSet.load(cand_path).sequences
    tok_path = run_dir.tokenizer_file
    centres = ActionTokenizer.load(tok_path).centres if tok_path.is_file() else None
    if centres is None:
        problems.append(f"{tok_path}: missing, the candidate figure shows no increment tokens")
    png = plot_candidates(candidates, centres, out / f"candidates_{stem}.png")
    lines += ["### Candidate set and action tokens", "", f"From `{cand_path}`" + (f" and `{tok_path}`." if centres is not None else "."), "",
              f"![candidates]({png.name})", ""]

    config_path = run_dir.config_file
    dataset = run_dir.config().get("data", {}).get("dataset", "") if config_path.is_file() else ""
    eval_json = run_dir.eval_file("wm")
    samples_file = json.loads(eval_json.read_text()).get("samples_file", "") if eval_json.is_file() else ""
    if not dataset or not Path(dataset).is_dir():
        problems.append(f"{config_path}: its dataset {dataset!r} is not there, so the surface and plans figures of `{name}` are skipped")
        return lines + [f"*(compatibility surface and plans skipped: dataset {dataset!r} not found)*", ""]
    ds = NavDataset(dataset)
    horizon = candidates.shape[1]
    samples_path = Path(samples_file) if samples_file else (
        find_eval_samples(dataset, "test", horizon) or eval_samples_path(dataset, "test", horizon))
    if not samples_path.is_file():
        problems.append(f"{samples_path}: no test sample list (run `lwmnav eval wm` first), so the surface and plans figures are skipped")
        return lines + [f"*(compatibility surface and plans skipped: {samples_path} not found)*", ""]
    samples, _ = read_eval_samples(samples_path)
    model, size = load_scorer(run)
    image = run_dir.image(size)
    trajs = ds.poses_for_evaluation("test")

    def pictures(traj, t):
        raw = load_image(traj.image_path(t), image)
        return raw, to_tensor(raw, image)

    s = samples[min(cfg.surface_sample, len(samples) - 1)]
    traj = trajs.by_name(s.traj)
    (obs_raw, obs), (goal_raw, goal) = pictures(traj, s.t), pictures(traj, s.goal)
    true_goal = goal_pose_in_robot_frame(traj, s.t, s.goal)
    grid = compatibility_grid(model, obs, goal, horizon, points=cfg.grid_points)
    png = plot_compatibility_surface(grid, obs_raw, goal_raw, true_goal, out / f"surface_{stem}.png")
    err = float(np.hypot(grid.peak[0] - true_goal[0], grid.peak[1] - true_goal[1]))
    lines += ["### Compatibility surface", "",
              f"Checkpoint `{run}`, dataset `{dataset}`, test sample {s.traj} keyframe {s.t} → goal keyframe {s.goal}. "
              f"C at the last step of a straight {horizon}-step sequence to each (x, y); true goal ({true_goal[0]:.2f}, {true_goal[1]:.2f}) m, "
              f"peak of C ({grid.peak[0]:.2f}, {grid.peak[1]:.2f}) m, {err:.2f} m apart.", "", f"![surface]({png.name})", ""]

    if cfg.plans:
        picks = np.linspace(0, len(samples) - 1, cfg.plans).round().astype(int)
        panels = []
        cand_t = torch.from_numpy(candidates).float()
        for k in picks:
            s = samples[int(k)]
            traj = trajs.by_name(s.traj)
            (obs_raw, obs), (goal_raw, goal) = pictures(traj, s.t), pictures(traj, s.goal)
            true_path, _ = future_waypoints(traj.position, traj.yaw, s.t, s.gap)
            panels.append(PlanPanel(obs_raw, goal_raw, model.score(obs, goal, cand_t).float().numpy(), true_path,
                                    goal_pose_in_robot_frame(traj, s.t, s.goal)))
        png = plot_plans(panels, candidates, out / f"plans_{stem}.png")
        lines += ["### Plans", "", f"Checkpoint `{run}`, test samples {', '.join(str(int(k)) for k in picks)} of `{samples_path}`: "
                  "every candidate coloured by its best score, the plan (i*, j*) in red, the true path dashed.", "",
                  f"![plans]({png.name})", ""]
    return lines


def _html(markdown_text: str, folder: Path) -> str:
    """Self-contained HTML: the Markdown rendered, every PNG inlined as a data URI."""
    import base64
    import re

    import markdown

    body = markdown.markdown(markdown_text, extensions=["tables", "fenced_code"])

    def inline(match: re.Match) -> str:
        src = match.group(1)
        path = folder / src
        if not path.is_file():
            return match.group(0)
        return f'src="data:image/png;base64,{base64.b64encode(path.read_bytes()).decode()}"'

    body = re.sub(r'src="([^"]+\.png)"', inline, body)
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.45}"
             "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 8px}img{max-width:100%}")
    return f"<!doctype html><html><head><meta charset='utf-8'><title>lwmnav report</title><style>{style}</style></head><body>{body}</body></html>\n"


def build_run_report(cfg: RunReportConfig) -> dict:
    """Write ``report.md``, ``report.html`` and the figures; a missing input skips its part, named in ``problems``."""
    import shutil


    root = Path(cfg.run)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such run folder")
    out = Path(cfg.out) if cfg.out else root / "report"
    out.mkdir(parents=True, exist_ok=True)
    problems: list[str] = []
    lines = [f"# lwmnav report: `{root}`", ""]
    sections = 0

    for run in _world_model_runs(root, out):
        try:
            lines += _world_model_section(root, run, out, cfg, problems)
            sections += 1
        except (OSError, ValueError, KeyError) as exc:
            problems.append(f"world model `{run}`: {type(exc).__name__}: {exc}")

    tb_runs = [p.parent for p in sorted(root.rglob(TENSORBOARD_DIR)) if p.is_dir() and out not in p.parents]
    if tb_runs:
        lines += ["## Training curves", ""]
        for run in tb_runs:
            name = _label(root, run)
            try:
                curves = tensorboard_scalars(run, CURVE_TAGS)
            except (OSError, ValueError) as exc:
                problems.append(f"{RunDir(run).tensorboard_dir}: unreadable ({exc})")
                continue
            if not curves:
                problems.append(f"{RunDir(run).tensorboard_dir}: none of {CURVE_TAGS} logged")
                continue
            png = plot_curves({name: curves}, out / f"curves_{name.replace('/', '_')}.png")
            lines += [f"`{name}` (from `{RunDir(run).tensorboard_dir}`): {', '.join(curves)}.", "", f"![curves {name}]({png.name})", ""]
            sections += 1

    tables = [p for p in sorted(root.rglob("*.md")) if p.name in TABLE_FILES and out not in p.parents]
    if tables:
        lines += ["## Results tables", ""]
        for path in tables:
            # Images the table file links are relative to its own folder; the report shows maps itself.
            text = "\n".join(line for line in path.read_text().strip().splitlines() if not line.startswith("!["))
            lines += [f"### `{_label(root, path.parent)}/{path.name}`", "", text, ""]
        sections += 1

    for nav_json in sorted(root.rglob("nav.json")):
        if out in nav_json.parents:
            continue
        nav = json.loads(nav_json.read_text())
        maps = [nav_json.parent / m for m in nav.get("maps", [])]
        present = [m for m in maps if m.is_file()]
        if len(present) < len(maps):
            problems.append(f"{nav_json}: {len(maps) - len(present)} of its {len(maps)} episode maps are missing")
        lines += [f"## Navigation episodes `{_label(root, nav_json.parent)}`", "",
                  f"Top-down maps of episodes from `{nav_json}` (every navigator's path in each held-out world).", ""]
        for m in present:
            copy = out / f"nav_{_label(root, nav_json.parent).replace('/', '_')}_{m.name}"
            shutil.copyfile(m, copy)
            lines += [f"![{m.stem}]({copy.name})", ""]
        sections += 1

    if problems:
        lines += ["## Not included", "", *[f"- {p}" for p in problems], ""]
    if not sections:
        problems.append(f"{root}: no world-model run, TensorBoard log, results table or navigation result found")
    text = "\n".join(lines) + "\n"
    atomic_write_text(out / "report.md", text)
    atomic_write_text(out / "report.html", _html(text, out))
    return {"markdown": str(out / "report.md"), "html": str(out / "report.html"), "problems": problems,
            "figures": sorted(p.name for p in out.glob("*.png"))}
