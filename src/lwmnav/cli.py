"""`lwmnav` — the one command-line entry point.

Every subcommand takes its config as a dataclass: ``--config PRESET.yaml`` then
``--field value`` flags (see ``lwmnav.config``). ``lwmnav SUBCOMMAND --help`` lists them.

Over 600 lines because every subcommand's parser is declared here, beside the others (one
place for the command line's words and flags); each handler imports its module when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass
from typing import Any, Callable

from lwmnav.config import add_config_arguments, config_from_args
from lwmnav.errors import LwmnavError


def _resolve(target: str) -> Any:
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)


#: the command words of the command line being parsed (``("eval", "nav")``); None: all
#: commands get their flags (``build_parser()`` without a command line, as the docs test uses it)
_SELECTED: tuple[str, ...] | None = None


def _selected(parser: argparse.ArgumentParser) -> bool:
    """Whether ``parser``'s command is the one on the command line. Only that one gets its
    flags, so ``lwmnav --help`` and every command import only the config classes they use
    (building them all imported torch and took seconds)."""
    path = tuple(parser.prog.split()[1:])
    return _SELECTED is None or _SELECTED[: len(path)] == path


def _config_command(group: argparse._SubParsersAction, name: str, help: str, config: type | str, func,
                    **parser_kwargs: Any) -> argparse.ArgumentParser:
    """A subcommand whose flags are the fields of ``config`` (a class, or ``module:Class``
    imported only when the command is the one being run; see lwmnav.config)."""
    parser = group.add_parser(name, help=help, **parser_kwargs)
    if _selected(parser):
        add_config_arguments(parser, _resolve(config) if isinstance(config, str) else config)
    parser.set_defaults(func=func)
    return parser


def _data_commands(sub: argparse._SubParsersAction) -> None:
    data = sub.add_parser("data", help="inspect, split and load trajectory datasets")
    dsub = data.add_subparsers(dest="data_command", required=True, metavar="COMMAND")

    check = dsub.add_parser("check", help="validate a dataset (GNM layout) and print a summary")
    check.add_argument("dataset", help="dataset folder (trajectory folders + optional lwmnav_dataset.yaml)")
    check.add_argument("--max-jump-m", type=float, default=None, help="largest plausible distance between keyframes (default: max(2 m, 10 x waypoint spacing))")
    check.add_argument("--no-verify-images", action="store_true", help="only check that images exist, do not decode them")
    check.set_defaults(func=_cmd_data_check)

    _config_command(dsub, "split", "write the fixed-seed test / half A / half B split lists", "lwmnav.data.dataset:SplitConfig", _cmd_data_split)
    _config_command(dsub, "samples", "write the standard evaluation sample list (design.md §3)", "lwmnav.data.dataset:EvalSamplesConfig",
                    _cmd_data_samples)

    _config_command(dsub, "closed-loop", "closed-loop pose pairs from eval nav rollouts in training worlds (the encoder's --data.closed-loop)",
                    "lwmnav.eval.closed_loop_pairs:ClosedLoopPairsConfig", _cmd_data_closed_loop)

    resample = dsub.add_parser("resample", help="keep a keyframe after every N metres of travel")
    resample.add_argument("input", help="source dataset folder")
    resample.add_argument("out", help="output dataset folder")
    resample.add_argument("--keyframe-spacing", type=float, default=0.2, help="metres of travel between keyframes (default 0.2)")
    resample.set_defaults(func=_cmd_data_resample)

    convert = dsub.add_parser("convert", help="convert raw robot recordings (RECON hdf5, ROS 1/2 bags) to the GNM layout")
    csub = convert.add_subparsers(dest="convert_command", required=True, metavar="FORMAT")
    _config_command(csub, "recon", "RECON hdf5 files → GNM layout + manifest (resumable, --workers N)", "lwmnav.data.convert.recon:ReconConvertConfig",
                    _cmd_data_convert_recon)
    _config_command(csub, "rosbag", "ROS 1 .bag / ROS 2 bags → GNM layout + manifest (presets: configs/rosbag/*.yaml)",
                    "lwmnav.data.convert.rosbag:RosbagConvertConfig", _cmd_data_convert_rosbag)


def _cmd_data_check(args: argparse.Namespace) -> int:
    from lwmnav.data.check import check_dataset

    report = check_dataset(args.dataset, max_jump_m=args.max_jump_m, verify_images=not args.no_verify_images)
    for problem in report.problems:
        print(problem)
    print(report.summary())
    return 1 if report.errors else 0


def _cmd_data_closed_loop(args: argparse.Namespace) -> int:
    from lwmnav.eval.closed_loop_pairs import ClosedLoopPairsConfig, write_closed_loop_pairs

    write_closed_loop_pairs(config_from_args(ClosedLoopPairsConfig, args))
    return 0


def _cmd_data_split(args: argparse.Namespace) -> int:
    from lwmnav.data.dataset import NavDataset, SplitConfig

    cfg = config_from_args(SplitConfig, args)
    ds = NavDataset(cfg.dataset, split_seed=cfg.seed, test_fraction=cfg.test_fraction)
    ds.write_splits(seed=cfg.seed)
    s = ds.splits
    print(f"{cfg.dataset}: test {len(s.test)}, half A {len(s.train_a)}, half B {len(s.train_b)} trajectories (seed {cfg.seed})")
    for problem in ds.split_size_problems():
        print(f"warning: {problem}")
    return 0


def _cmd_data_samples(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lwmnav.config import to_dict
    from lwmnav.data.dataset import EvalSamplesConfig, NavDataset, eval_samples_path, make_eval_samples, write_eval_samples

    cfg = config_from_args(EvalSamplesConfig, args)
    ds = NavDataset(cfg.dataset)
    trajs = ds.poses_for_evaluation(cfg.split)
    samples = make_eval_samples(trajs, cfg.horizon, cfg.stride, cfg.gap_min, cfg.gap_max, cfg.seed, cfg.distractors)
    out = Path(cfg.out) if cfg.out else eval_samples_path(cfg.dataset, cfg.split, cfg.horizon)
    meta = {"split": cfg.split, "horizon": cfg.horizon, "gap_min": cfg.gap_min, "gap_max": cfg.gap_max, "stride": cfg.stride,
            "seed": cfg.seed, "config": to_dict(cfg), "dataset": ds.manifest.name}
    write_eval_samples(out, samples, meta)
    print(f"{out}: {len(samples)} samples from {len(trajs)} {cfg.split} trajectories")
    return 0


def _cmd_data_resample(args: argparse.Namespace) -> int:
    from lwmnav.data.trajectory import resample_dataset

    stats = resample_dataset(args.input, args.out, args.keyframe_spacing)
    print(
        f"{args.out}: {stats['trajectories']} trajectories, {stats['keyframes_before']} → {stats['keyframes_after']} "
        f"keyframes at {args.keyframe_spacing} m ({stats['skipped']} already done)"
    )
    return 0


def _cmd_data_convert_recon(args: argparse.Namespace) -> int:
    from lwmnav.data.convert.recon import ReconConvertConfig, convert_recon

    summary = convert_recon(config_from_args(ReconConvertConfig, args))
    print(summary.text())
    return 1 if summary.failed else 0


def _cmd_data_convert_rosbag(args: argparse.Namespace) -> int:
    from lwmnav.data.convert.rosbag import RosbagConvertConfig, convert_rosbags

    summary = convert_rosbags(config_from_args(RosbagConvertConfig, args))
    print(summary.text())
    return 1 if summary.failed else 0


def _actions_commands(sub: argparse._SubParsersAction) -> None:
    actions = sub.add_parser("actions", help="candidate action sequences and the action-token vocabulary")
    asub = actions.add_subparsers(dest="actions_command", required=True, metavar="COMMAND")
    _config_command(asub, "fit", "k-means 64 candidate sequences and 64 increment tokens on half A",
                    "lwmnav.train.vocabulary:VocabularyConfig", _cmd_actions_fit)


def _cmd_actions_fit(args: argparse.Namespace) -> int:
    from lwmnav.train.vocabulary import VocabularyConfig, fit_vocabulary

    cfg = config_from_args(VocabularyConfig, args)
    stats = fit_vocabulary(cfg)
    rt = stats["test_roundtrip_max_error_m"]
    print(f"{cfg.out}: {cfg.centres} candidates and tokens from {stats['train_sequences']} half-A sequences "
          f"(H={cfg.horizon}) in {stats['seconds']:.1f} s")
    print(f"  token centre spacing {stats['token_centre_spacing_m']:.4f} m, covering radius {stats['token_covering_radius_m']:.4f} m")
    if rt:
        print(f"  test round-trip error (max per path): median {rt['median']:.4f} m, p95 {rt['p95']:.4f} m, max {rt['max']:.4f} m")
    return 0


@dataclass(frozen=True)
class TrainCommand:
    """One `lwmnav train NAME`: its run config (``module:Class``), the function that trains it
    (``module:function``, or a callable taking the run) and what it prints after the summary."""

    name: str
    help: str
    run: str
    train: str | Callable[[Any], dict]
    report: Callable[[Any, dict], None] | None = None


def _report_encoder(run: Any, summary: dict) -> None:
    print(f"encoder weights: {summary['encoder_file']} (use it as --model.encoder.weights)")


def _train_grpo(run: Any) -> dict:
    from lwmnav.eval.policy_metrics import true_pe_tracker
    from lwmnav.runs import RunDir
    from lwmnav.train.grpo import train_grpo

    horizon = RunDir(run.policy).model_config("policy")["horizon"]  # train_grpo loads the weights
    evaluate = true_pe_tracker(run.data.dataset, horizon, run.eval.samples) if run.eval.samples else None
    return train_grpo(run, evaluate)


def _report_grpo(run: Any, summary: dict) -> None:
    if summary.get("eval"):
        first, last = summary["eval"][0], summary["eval"][-1]
        print(f"  true PE on {run.eval.samples} test samples: {first['true_pe']:.3f} m at step {first['step']} → "
              f"{last['true_pe']:.3f} m at step {last['step']}")


TRAIN_COMMANDS = [
    TrainCommand("encoder", "pretrain a from-scratch encoder on unlabeled frames (masked image / cross-view completion)",
                 "lwmnav.train.encoder:EncoderPretrainRun", "lwmnav.train.encoder:pretrain_encoder", _report_encoder),
    TrainCommand("wm", "train a latent world model with counterfactual sequences (design.md §2)",
                 "lwmnav.train.wm:WMTrainRun", "lwmnav.train.wm:train_world_model"),
    TrainCommand("dino-wm", "train the DINO-WM baseline: frozen pretrained encoder, next-feature predictor (design.md §4)",
                 "lwmnav.train.wm_baselines:DinoWMTrainRun", "lwmnav.train.wm_baselines:train_dino_wm"),
    TrainCommand("nwm", "train the scaled-down NWM baseline: a conditional diffusion transformer of future frames (design.md §4)",
                 "lwmnav.train.wm_baselines:NWMTrainRun", "lwmnav.train.wm_baselines:train_nwm"),
    TrainCommand("policy", "train the LWM token policy on a labels file (design.md §5)",
                 "lwmnav.train.policy:PolicyTrainRun", "lwmnav.train.policy:train_policy"),
    TrainCommand("grpo", "reinforce a token policy inside a frozen world model (design.md §6)",
                 "lwmnav.train.grpo:GRPORun", _train_grpo, _report_grpo),
    TrainCommand("bc", "train the BC (ViNT/GNM-like) baseline on half A's true actions (design.md §5)",
                 "lwmnav.train.baselines:BCTrainRun", "lwmnav.train.baselines:train_bc"),
    TrainCommand("nomad", "train the NoMaD baseline (goal-masked diffusion policy) on half A's true actions (design.md §5)",
                 "lwmnav.train.baselines:NoMaDTrainRun", "lwmnav.train.baselines:train_nomad"),
]


def _train_commands(sub: argparse._SubParsersAction) -> None:
    train = sub.add_parser("train", help="train world models and policies (torchrun-ready)")
    tsub = train.add_subparsers(dest="train_command", required=True, metavar="COMMAND")
    for command in TRAIN_COMMANDS:
        parser = _config_command(tsub, command.name, command.help, command.run, _cmd_train)
        parser.set_defaults(train_command_spec=command)


def _cmd_train(args: argparse.Namespace) -> int:
    command: TrainCommand = args.train_command_spec
    run = config_from_args(_resolve(command.run), args)
    train = _resolve(command.train) if isinstance(command.train, str) else command.train
    summary = train(run)
    _print_train_summary(run.train.out, summary)
    if command.report is not None:
        command.report(run, summary)
    return 0


def _print_train_summary(out: str, s: dict) -> None:
    print(
        f"{out}: {s['steps']}/{s['total_steps']} steps in {s['seconds']:.0f} s "
        f"({s['samples_per_second']:.1f} samples/s, {s['processes']} process(es)), "
        + (f"final loss {s['final_loss']:.4f}, " if s["final_loss"] is not None else "nothing left to train, ")
        + (f"{s['parameters'] / 1e6:.2f} M parameters, " if "parameters" in s else "")
        + f"{s['train_samples']} training samples"
        + (" — stopped at the time limit" if s["stopped_early"] else "")
        + (f", {s['bad_frames']} unreadable frame(s) skipped" if s.get("bad_frames") else "")
    )


def _label_commands(sub: argparse._SubParsersAction) -> None:
    _config_command(sub, "label", "pseudo-label unlabeled video (half B) with a world model (design.md §5)", "lwmnav.label:LabelConfig", _cmd_label)


def _cmd_label(args: argparse.Namespace) -> int:
    from lwmnav.eval.policy_metrics import label_with_quality
    from lwmnav.label import LabelConfig

    cfg = config_from_args(LabelConfig, args)
    summary = label_with_quality(cfg)
    quality = summary["quality"]
    steps = summary["label_steps"]
    print(f"{summary['labels']}: {summary['pairs']} {cfg.split} pairs labelled from {cfg.source} in {summary['seconds']:.0f} s, "
          f"{steps['mean']:.1f} steps per label ({steps['min']}–{steps['max']})")
    print(f"  label quality against the true poses: PE {quality['pe']:.3f} m (median {quality['pe_median']:.3f}), "
          f"OE {quality['oe'] * 57.29578:.1f}°")
    return 0


def _eval_commands(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser("eval", help="evaluate world models, policies and navigators")
    esub = ev.add_subparsers(dest="eval_command", required=True, metavar="COMMAND")
    _config_command(esub, "wm", "PE, OE, ACC3, ACC5 and controls of a world model on the fixed test samples", "lwmnav.eval.wm_metrics:EvalWMConfig", _cmd_eval_wm)
    _config_command(esub, "policy", "PE/OE of a policy's final waypoint on the fixed test samples", "lwmnav.eval.policy_metrics:EvalPolicyConfig",
                    _cmd_eval_policy)
    _config_command(esub, "nav", "closed-loop navigation in held-out simulator worlds (SR, SPL, collisions, SSIM; --mode topomap: "
                    "long-range on maps built from prior traversals)", "lwmnav.eval_nav:EvalNavModesConfig", _cmd_eval_nav)


def _cmd_eval_nav(args: argparse.Namespace) -> int:
    from lwmnav.eval_nav import EvalNavModesConfig, eval_nav_modes

    eval_nav_modes(config_from_args(EvalNavModesConfig, args))
    return 0


def _cmd_eval_policy(args: argparse.Namespace) -> int:
    from lwmnav.eval.policy_metrics import TABLE_HEADER, EvalPolicyConfig, bearing_markdown, markdown_row, run_eval_policy

    cfg = config_from_args(EvalPolicyConfig, args)
    result = run_eval_policy(cfg)
    print(TABLE_HEADER)
    print(markdown_row(cfg.checkpoint, result["metrics"]))
    print()
    print(bearing_markdown(result["metrics"]))
    return 0


def _cmd_eval_wm(args: argparse.Namespace) -> int:
    from lwmnav.eval.wm_metrics import EvalWMConfig, markdown_table, run_eval_wm

    cfg = config_from_args(EvalWMConfig, args)
    result = run_eval_wm(cfg)
    print(markdown_table(result["metrics"], cfg.checkpoint))
    return 0


def _calibrate_commands(sub: argparse._SubParsersAction) -> None:
    cal = sub.add_parser("calibrate", help="calibrate a navigator's decisions on a dataset's test pairs")
    csub = cal.add_subparsers(dest="calibrate_command", required=True, metavar="COMMAND")
    _config_command(csub, "arrival", "the STOP threshold of an LWM world model (standing still's compatibility) or of BC / NoMaD "
                    "(their distance head) → RUN/arrival.json", "lwmnav.eval.calibrate:CalibrateArrivalConfig",
                    _cmd_calibrate_arrival)


def _cmd_calibrate_arrival(args: argparse.Namespace) -> int:
    from lwmnav.eval.calibrate import CalibrateArrivalConfig, calibrate_arrival

    calibrate_arrival(config_from_args(CalibrateArrivalConfig, args))
    return 0


def _report_commands(sub: argparse._SubParsersAction) -> None:
    report = sub.add_parser("report", help="figures and tables from saved results: `lwmnav report RUN_DIR`, or `report grpo`")
    rsub = report.add_subparsers(dest="report_command", required=True, metavar="COMMAND")
    run = _config_command(rsub, "run", "one report (Markdown + self-contained HTML) of a run folder: tables, figures, maps",
                          "lwmnav.report:RunReportConfig", _cmd_report_run)
    run.add_argument("run_dir", nargs="?", default=None, help="the run folder (same as --run)")
    _config_command(rsub, "grpo", "PE before/after GRPO per initial policy, reward/KL/true-PE curves (paper Fig. 4)", "lwmnav.report:GRPOReportConfig",
                    _cmd_report_grpo)
    nav = rsub.add_parser("nav", help="recompute a saved nav.json's metrics and nav.md from its episode records (no episode rerun)")
    nav.add_argument("nav_json", help="nav.json written by `lwmnav eval nav`")
    nav.set_defaults(func=_cmd_report_nav)


def _cmd_report_run(args: argparse.Namespace) -> int:
    from lwmnav.report import RunReportConfig, build_run_report

    if args.run_dir:
        setattr(args, "cfg__run", args.run_dir)
    result = build_run_report(config_from_args(RunReportConfig, args))
    for problem in result["problems"]:
        print(f"not included: {problem}")
    print(f"report: {result['markdown']} and {result['html']} ({len(result['figures'])} figures)")
    return 0


def _cmd_report_grpo(args: argparse.Namespace) -> int:
    from lwmnav.report import GRPOReportConfig, grpo_comparison

    cfg = config_from_args(GRPOReportConfig, args)
    result = grpo_comparison(cfg.parsed(), cfg.out)
    print(result["table"])
    print(f"figure: {result['figure']}")
    return 0


def _cmd_report_nav(args: argparse.Namespace) -> int:
    from lwmnav.rescore import rescore_nav

    rescore_nav(args.nav_json)
    print(f"rewritten: {args.nav_json} and nav.md beside it")
    return 0


def _demo_commands(sub: argparse._SubParsersAction) -> None:
    _config_command(sub, "demo", "the whole pipeline on the embedded simulator, with a report (make demo)", "lwmnav.pipeline:DemoConfig", _cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    from lwmnav.pipeline import DemoConfig, run_demo
    from lwmnav.pretrained.demo import run_pretrained_demo

    cfg = config_from_args(DemoConfig, args)
    (run_pretrained_demo if cfg.pretrained else run_demo)(cfg)
    return 0


def _sim_commands(sub: argparse._SubParsersAction) -> None:
    """`lwmnav sim …` — the embedded simulator (owned by lwmnav.sim)."""
    sim = sub.add_parser("sim", help="embedded simulator: generate exploration datasets, draw world maps")
    ssub = sim.add_subparsers(dest="sim_command", required=True, metavar="COMMAND")

    _config_command(ssub, "generate", "write an exploration dataset (GNM layout + manifest); resumes an interrupted run",
                    "lwmnav.sim.generate:GenerateConfig", _cmd_sim_generate,
                    description="Explore procedural worlds with a noisy unicycle robot and write keyframes every "
                    "`keyframe_spacing_m` of travel. Existing trajectory folders are kept (resume).")

    _config_command(ssub, "map", "draw a world from above as PNG (with a dataset's trajectories)", "lwmnav.sim.topdown:TopdownMapConfig",
                    _cmd_sim_map, description="Either --dataset DIR --world w0003 (draws that world's trajectories) or --seed N.")


def _cmd_sim_generate(args: argparse.Namespace) -> int:
    from lwmnav.sim.generate import GenerateConfig, generate_dataset

    generate_dataset(config_from_args(GenerateConfig, args))
    return 0


def _cmd_sim_map(args: argparse.Namespace) -> int:
    from lwmnav.sim.topdown import TopdownMapConfig, draw_map

    path = draw_map(config_from_args(TopdownMapConfig, args))
    print(f"wrote {path}")
    return 0


def _ablate_commands(sub: argparse._SubParsersAction) -> None:
    _config_command(sub, "ablate", "train and evaluate a grid of world models; write the paper's Tables 1, 3 and 4", "lwmnav.ablate:AblateConfig",
                    _cmd_ablate)


def _cmd_ablate(args: argparse.Namespace) -> int:
    import shlex

    from lwmnav.ablate import AblateConfig, run_ablation

    # The command as given, for the tables: the preset and the explicit flags.
    words = ["lwmnav", "ablate"] + (["--config", str(args.config)] if args.config else [])
    for key, value in vars(args).items():
        if key.startswith("cfg__"):
            words += ["--" + key[len("cfg__"):].replace("_", "-"), str(value)]
    run_ablation(config_from_args(AblateConfig, args), command=shlex.join(words))
    return 0


def _export_commands(sub: argparse._SubParsersAction) -> None:
    export = sub.add_parser("export", help="trained navigators for a robot's computer (ONNX Runtime, no torch)")
    xsub = export.add_subparsers(dest="export_command", required=True, metavar="FORMAT")
    _config_command(xsub, "onnx", "an LWM world-model, LWM policy, BC or NoMaD run as one .onnx file, checked against PyTorch before it is written "
                    "(run it with `eval nav --navigators onnx:FILE` or lwmnav.navigate.onnx.OnnxNavigator)",
                    "lwmnav.deploy.export:ExportOnnxConfig",
                    _cmd_export_onnx)


def _cmd_export_onnx(args: argparse.Namespace) -> int:
    from lwmnav.deploy.export import ExportOnnxConfig, export_onnx

    result = export_onnx(config_from_args(ExportOnnxConfig, args))
    parity = result["parity"]
    if result["precision"] == "float32":
        print(f"wrote {result['out']} ({result['model']} {result['kind']}, {result['bytes'] / 1e6:.1f} MB): max |ONNX − PyTorch| "
              f"{parity['max_abs_diff']:.2g} on {parity['inputs']}")
        return 0
    a = result["agreement"]
    print(f"wrote {result['out']} ({result['model']} {result['kind']}, {result['precision']}, {result['bytes'] / 1e6:.1f} MB): "
          f"the float32 graph within {parity['max_abs_diff']:.2g} of PyTorch; int8 against PyTorch float32 on {a['inputs']}: "
          f"|Δscore| max {a['max_abs_diff']:.3g}, median {a['median_abs_diff']:.2g}; the same plan (i*, j*) on {a['argmax_agree']} of "
          f"{a['pairs']} ({a['argmax_agree_share']:.0%}); the plan's goal pose moved {a['goal_shift_m_mean']:.3f} m on average "
          f"(at most {a['max_goal_shift_m']:.3f} m allowed), {a['goal_shift_m_max']:.3f} m on its worst pair")
    return 0


def _map_commands(sub: argparse._SubParsersAction) -> None:
    maps = sub.add_parser("map", help="topological maps for long-range navigation: build from recorded traversals, draw")
    msub = maps.add_subparsers(dest="map_command", required=True, metavar="COMMAND")
    _config_command(msub, "build", "a graph file from traversals (GNM layout) and a world-model run: keyframe nodes, sequential edges, "
                    "world-model shortcuts", "lwmnav.topomap.build:MapBuildConfig", _cmd_map_build)
    _config_command(msub, "show", "draw a graph file as a PNG (over recorded poses, or as a graph layout)", "lwmnav.topomap.show:MapShowConfig", _cmd_map_show)


def _cmd_map_build(args: argparse.Namespace) -> int:
    from lwmnav.topomap.build import MapBuildConfig, map_build

    map_build(config_from_args(MapBuildConfig, args))
    return 0


def _cmd_map_show(args: argparse.Namespace) -> int:
    from lwmnav.topomap.show import MapShowConfig, show_map

    show_map(config_from_args(MapShowConfig, args))
    return 0


def _pretrained_commands(sub: argparse._SubParsersAction) -> None:
    pre = sub.add_parser("pretrained", help="the shipped simulator models (name them pretrained/NAME): kind, size, recipe, measured metrics")
    pre.add_argument("names", nargs="*", metavar="NAME", help="only these models (default: all)")
    pre.add_argument("--verify", action="store_true", help="check every file of each against its manifest (sha256, size, format)")
    pre.add_argument("--json", action="store_true", help="print the catalogue (recipes and metrics) as JSON")
    pre.set_defaults(func=_cmd_pretrained)


def _cmd_pretrained(args: argparse.Namespace) -> int:
    import json

    from lwmnav.pretrained import SHIPPED_DIR, PretrainedError, listing, names, read_entry, verify

    shipped = names()
    unknown = [n for n in args.names if n not in shipped]
    if unknown:
        raise PretrainedError(f"no shipped model {', '.join(unknown)}; shipped: {', '.join(shipped) or 'none'}")
    chosen = args.names or shipped
    if args.verify:
        for name in chosen:
            manifest = verify(SHIPPED_DIR / name, force=True)
            print(f"{name}: {len(manifest['files'])} files match {SHIPPED_DIR / name / 'manifest.json'}")
        return 0
    entries = [read_entry(name) for name in chosen]
    print(json.dumps(entries, indent=2) if args.json else listing(entries), end="" if not args.json else "\n")
    return 0


def _runs_commands(sub: argparse._SubParsersAction) -> None:
    rsub = sub.add_parser("runs", help="run folders").add_subparsers(dest="runs_command", required=True, metavar="COMMAND")
    copy = rsub.add_parser("copy", help="copy a run folder; its config, summary and evaluations name the copy (and --rename's folders)")
    copy.add_argument("src", help="the run folder")
    copy.add_argument("dst", help="where the copy goes (refused when it exists, unless --overwrite)")
    copy.add_argument("--rename", action="append", default=[], metavar="OLD=NEW", help="another folder the run names, as the copy "
                      "should name it (e.g. a world model's encoder run; a prefix such as runs/ship=runs/next renames all under it)")
    copy.add_argument("--skip", action="append", default=[], metavar="NAME", help="an entry of the run folder to leave out (e.g. tb)")
    copy.add_argument("--keep-paths", action="store_true", help="copy the text files as they are (no path rewritten)")
    copy.add_argument("--overwrite", action="store_true", help="replace an existing destination")
    copy.set_defaults(func=_cmd_runs_copy)


def _cmd_runs_copy(args: argparse.Namespace) -> int:
    from lwmnav.run_copy import copy_run, parse_renames

    print(copy_run(args.src, args.dst, parse_renames(args.rename), tuple(args.skip), args.keep_paths, args.overwrite).summary(args.src, args.dst))
    return 0


COMMAND_GROUPS: list[Callable[[argparse._SubParsersAction], None]] = [
    _data_commands,
    _sim_commands,
    _actions_commands,
    _train_commands,
    _label_commands,
    _eval_commands,
    _calibrate_commands,
    _ablate_commands,
    _report_commands,
    _export_commands,
    _map_commands,
    _demo_commands,
    _pretrained_commands,
    _runs_commands,
]


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole command line; given ``argv``, only its command gets its flags (see :func:`_selected`)."""
    global _SELECTED
    _SELECTED = None if argv is None else tuple(a for a in _leading_words(argv))
    parser = argparse.ArgumentParser(
        prog="lwmnav",
        description="Visual robot navigation with latent world models.",
    )
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of input errors too (anywhere on the command line; other errors always show it)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in COMMAND_GROUPS:
        register(sub)
    return parser


REPORT_COMMANDS = ("run", "grpo", "nav", "-h", "--help")


def _leading_words(argv: list[str]):
    """The command words at the start of a command line (up to its first flag)."""
    for a in argv:
        if a.startswith("-"):
            return
        yield a


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    if len(argv) > 1 and argv[0] == "report" and argv[1] not in REPORT_COMMANDS:
        argv.insert(1, "run")  # `lwmnav report RUN_DIR` is `lwmnav report run RUN_DIR`
    args = build_parser(argv).parse_args(argv)
    try:
        code = int(args.func(args) or 0)
    except (LwmnavError, FileNotFoundError, PermissionError) as exc:
        # Input the user can fix (a config value, a dataset or run file, a path): one line.
        # Any other exception is a bug and keeps its traceback.
        if debug:
            raise
        print(f"lwmnav: error: {exc}", file=sys.stderr)
        code = 2
    leave_process_group()
    return code


def leave_process_group() -> None:
    """A torchrun rank leaves its process group before the interpreter exits: a group left to the
    interpreter's teardown can abort the process (gloo's threads) or stall a peer (NCCL warns)."""
    dist = sys.modules.get("torch.distributed")
    if dist is not None and dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


if __name__ == "__main__":
    sys.exit(main())
