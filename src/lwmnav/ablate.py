"""`lwmnav ablate`: train and evaluate a grid of world models, write the paper's tables.

One YAML names the dataset, the per-cell budget and up to three tables:

* **Table 1** (``methods``): world models side by side — LWM presets, DINO-WM, NWM-small —
  each trained from its own preset and scored on the same test samples and candidate set.
* **Table 3** (``counterfactuals``): the LWM preset ``base`` (with ``base_overrides``, e.g. a
  pretrained encoder) with M ∈ ``m_values`` sequences per sample (M = 1: the ground truth alone).
* **Table 4** (``losses``): the same preset with each loss variant of design.md §2.

Every cell is a run folder under ``out/cells/`` with its config, seed, wall times and
metrics (``cell.json``); cells with identical settings are trained once and shared between
tables; a finished cell is skipped when the grid is run again, so an interrupted grid resumes.
The ``encoders`` presets are pretrained first (`lwmnav train encoder`), each once, and the
weights of encoder NAME replace ``${encoder.NAME}`` in any override (DINO-WM's frozen
encoder; an LWM starting from a pretrained encoder).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from lwmnav.config import ConfigError, field, from_dict, load_yaml, merge, nest_dotted, to_dict
from lwmnav.io import atomic_write_json, atomic_write_text
from lwmnav.runs import RunDir

import re
from lwmnav.eval.wm_metrics import EvalWMConfig, run_eval_wm
from lwmnav.train import wm_baselines
from lwmnav.train.encoder import EncoderPretrainRun, pretrain_encoder
from lwmnav.train.wm import WMTrainRun, train_world_model

ENCODER_PLACEHOLDER = re.compile(r"\$\{encoder\.([A-Za-z0-9_-]+)\}")
LOSS_NAMES = {"infonce": "InfoNCE", "contrastive_ranking": "Contrastive ranking", "mse": "MSE", "mse_log": "MSE with log (ours)"}


@dataclass
class MethodSpec:
    name: str = field("", help="row name in Table 1")
    kind: Literal["lwm", "dino_wm", "nwm"] = field("lwm", help="which world model the preset trains")
    config: str = field("", help="preset YAML of the method (e.g. configs/wm/tiny-p.yaml)")
    overrides: dict = field(default_factory=dict, help="dotted keys → values applied to the preset (`${encoder.NAME}`: a pretrained encoder)")
    eval_limit: int = field(0, help="score only this many test samples (0: all; NWM's generation is slow)")

    def __post_init__(self) -> None:
        if not self.name or not self.config:
            raise ConfigError(f"every method needs `name` and `config`. Got name={self.name!r}, config={self.config!r}")


@dataclass
class AblateConfig:
    dataset: str = field("", help="dataset folder (trained on half A, scored on the test split)")
    out: str = field("", help="output folder: cells/, tables (Markdown + CSV), ablate.json")
    seed: int = field(0, help="seed of every cell")
    max_steps: int = field(0, help="optimiser steps per cell (0: each preset's own)")
    max_minutes: float = field(0.0, help="wall-time cap per cell (0: each preset's own)")
    overrides: dict = field(default_factory=dict, help="dotted keys → values applied to every LWM cell (e.g. train.workers)")
    encoders: dict = field(default_factory=dict, help="NAME → `lwmnav train encoder` preset, pretrained first, for `${encoder.NAME}`")
    encoder_overrides: dict = field(default_factory=dict, help="dotted keys → values for every encoder preset (e.g. train.max_minutes)")
    methods: list[MethodSpec] = field(default_factory=list, help="Table 1 rows")
    base: str = field("", help="LWM preset of Tables 3 and 4")
    base_overrides: dict = field(default_factory=dict, help="dotted keys → values applied to the base of Tables 3 and 4 only (`${encoder.NAME}` too)")
    m_values: list[int] = field(default_factory=list, help="Table 3: M values (sequences per sample; empty: no table)")
    losses: list[str] = field(default_factory=list, help="Table 4: loss variants (empty: no table)")
    eval_batch_size: int = field(16, help="samples scored per forward pass")

    def __post_init__(self) -> None:
        if not self.dataset or not self.out:
            raise ConfigError("`dataset` and `out` must both be given")
        if (self.m_values or self.losses) and not self.base:
            raise ConfigError("`base` must name an LWM preset when `m_values` or `losses` is given")
        if any(m < 1 for m in self.m_values):
            raise ConfigError(f"`m_values` must all be ≥ 1. Got {self.m_values}")
        bad = [loss for loss in self.losses if loss not in LOSS_NAMES]
        if bad:
            raise ConfigError(f"`losses` must be among {list(LOSS_NAMES)}. Got {bad}")
        if not (self.methods or self.m_values or self.losses):
            raise ConfigError("nothing to run: give `methods`, `m_values` or `losses`")


@dataclass
class Cell:
    table: str
    label: str
    kind: str
    config: str
    overrides: dict
    eval_limit: int = 0

    def settings(self, cfg: AblateConfig) -> dict:
        return {"kind": self.kind, "config": self.config, "overrides": self.overrides, "seed": cfg.seed,
                "max_steps": cfg.max_steps, "max_minutes": cfg.max_minutes}


def cell_key(kind: str, run: Any) -> str:
    """Identical resolved configs (whatever table asked for them) share one folder."""
    resolved = to_dict(run)
    resolved["train"] = {k: v for k, v in resolved["train"].items() if k != "out"}
    blob = json.dumps({"kind": kind, "run": resolved}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


def plan_cells(cfg: AblateConfig) -> list[Cell]:
    cells = [Cell("methods", m.name, m.kind, m.config, {**(cfg.overrides if m.kind == "lwm" else {}), **m.overrides}, m.eval_limit)
             for m in cfg.methods]
    base = {**cfg.overrides, **cfg.base_overrides}
    cells += [Cell("counterfactuals", str(m), "lwm", cfg.base, {**base, "data.counterfactuals": m - 1}) for m in cfg.m_values]
    cells += [Cell("losses", loss, "lwm", cfg.base, {**base, "loss.kind": loss}) for loss in cfg.losses]
    return cells


def _substitute(value: Any, encoders: dict[str, str]) -> Any:
    if not isinstance(value, str):
        return value

    def weights(match: re.Match) -> str:
        if match.group(1) not in encoders:
            raise ConfigError(f"an override uses {match.group(0)} but `encoders` names only {sorted(encoders)}")
        return encoders[match.group(1)]

    return ENCODER_PLACEHOLDER.sub(weights, value)


def _run_class(kind: str):
    if kind == "lwm":
        return WMTrainRun, train_world_model

    if kind == "dino_wm":
        return wm_baselines.DinoWMTrainRun, wm_baselines.train_dino_wm
    return wm_baselines.NWMTrainRun, wm_baselines.train_nwm


def _build_run(cfg: AblateConfig, cell: Cell, out: str, encoders: dict[str, str]):
    run_cls, train_fn = _run_class(cell.kind)
    data = load_yaml(cell.config)
    overrides = {k: _substitute(v, encoders) for k, v in cell.overrides.items()}
    budget = {"train.seed": cfg.seed, "train.out": out, "data.dataset": cfg.dataset}
    if cfg.max_steps:
        budget["train.max_steps"] = cfg.max_steps
    if cfg.max_minutes:
        budget["train.max_minutes"] = cfg.max_minutes
    try:
        run = from_dict(run_cls, merge(data, nest_dotted({**overrides, **budget})))
    except ConfigError as exc:
        raise ConfigError(f"{cell.config} (cell {cell.table}/{cell.label}): {exc}") from None
    return run, train_fn


def _pretrain_encoder(cfg: AblateConfig, root: Path, name: str, preset: str) -> str:
    out = root / "encoders" / name
    done = out / "cell.json"
    if not done.is_file():
        print(f"[ablate] pretraining encoder {name} ({preset})", flush=True)
        budget = {"train.seed": cfg.seed, "train.out": str(out), "data.dataset": cfg.dataset}
        run = from_dict(EncoderPretrainRun, merge(load_yaml(preset), nest_dotted({**cfg.encoder_overrides, **budget})))
        run.train.resume = RunDir(out).has_checkpoint()
        start = time.perf_counter()
        summary = pretrain_encoder(run)
        atomic_write_json(done, {"config": to_dict(run), "summary": summary, "wall_seconds": time.perf_counter() - start})
    return str(RunDir(out).encoder_file)


def run_cell(cfg: AblateConfig, cell: Cell, root: Path, encoders: dict[str, str]) -> dict:
    run, train_fn = _build_run(cfg, cell, "cell", encoders)  # the folder follows from the resolved config
    out = root / "cells" / f"{cell.kind}-{cell_key(cell.kind, run)}"
    run.train.out = str(out)
    record_path = out / "cell.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else None
    if record is None or "train" not in record:
        run.train.resume = RunDir(out).has_checkpoint()  # an interrupted cell continues
        start = time.perf_counter()
        summary = train_fn(run)
        record = {"settings": cell.settings(cfg), "config": to_dict(run), "train": summary, "train_wall_seconds": time.perf_counter() - start,
                  "evals": {}}
        atomic_write_json(record_path, record)
    limit_key = str(cell.eval_limit)
    if limit_key not in record["evals"]:
        start = time.perf_counter()
        result = run_eval_wm(EvalWMConfig(checkpoint=str(out), dataset=cfg.dataset, batch_size=cfg.eval_batch_size, seed=cfg.seed,
                                          limit=cell.eval_limit, out=str(RunDir(out).eval_file(f"wm_limit{cell.eval_limit}"))))
        record["evals"][limit_key] = {"metrics": result["metrics"], "wall_seconds": time.perf_counter() - start}
        atomic_write_json(record_path, record)
    return {"folder": str(out), **record}


# ---------------------------------------------------------------------------------------
# Tables

COLUMNS = ["PE (m)", "OE (°)", "ACC3 (%)", "ACC5 (%)", "shuffled-goal PE (m)", "plan ms/sample", "steps", "train min", "samples", "seed"]


def _row(label: str, rec: dict, limit: int) -> list[str]:
    import math

    m = rec["evals"][str(limit)]["metrics"]
    deg = 180 / math.pi
    return [label, f"{m['pe']:.3f}", f"{m['oe'] * deg:.1f}", *("—" if m[k] is None else f"{100 * m[k]:.1f}" for k in ("acc3", "acc5")), f"{m['pe_shuffled']:.3f}",
            f"{m['score_ms_per_sample']:.1f}", str(rec["train"]["steps"]), f"{rec['train_wall_seconds'] / 60:.1f}", str(m["samples"]),
            str(rec["settings"]["seed"])]


TITLES = {
    "methods": ("Table 1: world models", "method"),
    "counterfactuals": ("Table 3: counterfactual sequences per sample", "M"),
    "losses": ("Table 4: loss functions", "loss"),
}


def write_tables(cfg: AblateConfig, results: list[tuple[Cell, dict]], root: Path, command: str) -> dict[str, str]:
    written = {}
    for table, (title, first) in TITLES.items():
        rows = [(c, r) for c, r in results if c.table == table]
        if not rows:
            continue
        header = [first, *COLUMNS]
        body = [_row(LOSS_NAMES.get(c.label, c.label) if table == "losses" else c.label, r, c.eval_limit) for c, r in rows]
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows([header + ["folder"], *(b + [r["folder"]] for b, (_, r) in zip(body, rows))])
        atomic_write_text(root / f"{table}.csv", buf.getvalue())
        m0 = rows[0][1]["evals"][str(rows[0][0].eval_limit)]["metrics"]
        md = [f"## {title}", "", f"    {command}", "",
              "| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(b) + " |" for b in body), "",
              f"Controls on the same samples: prior PE {m0['pe_prior']:.3f} m, random candidate {m0['pe_random']:.3f} m, "
              f"oracle {m0['pe_oracle']:.3f} m. Cell folders: " + ", ".join(f"`{Path(r['folder']).name}` ({c.label})" for c, r in rows) + "."]
        atomic_write_text(root / f"{table}.md", "\n".join(md) + "\n")
        written[table] = "\n".join(md)
    return written


def run_ablation(cfg: AblateConfig, command: str = "lwmnav ablate") -> dict:
    root = Path(cfg.out)
    root.mkdir(parents=True, exist_ok=True)
    encoders = {name: _pretrain_encoder(cfg, root, name, preset) for name, preset in cfg.encoders.items()}
    cells = plan_cells(cfg)
    results = []
    start = time.perf_counter()
    for k, cell in enumerate(cells):
        print(f"[ablate] cell {k + 1}/{len(cells)}: {cell.table} / {cell.label} ({cell.kind}, {cell.config})", flush=True)
        results.append((cell, run_cell(cfg, cell, root, encoders)))
        write_tables(cfg, results, root, command)
    tables = write_tables(cfg, results, root, command)
    summary = {"config": to_dict(cfg), "command": command, "wall_seconds_this_call": time.perf_counter() - start,
               "cells": [{"table": c.table, "label": c.label, **r} for c, r in results]}
    atomic_write_json(root / "ablate.json", summary)
    for text in tables.values():
        print(text + "\n")
    return summary
