"""Shipped checkpoints (issue #37): the demo's simulator models, as package data, found by name.

Each folder beside this file (``sim-encoder``, ``sim-lwm``, ``sim-lwm-policy``, ``sim-bc``,
``sim-nomad``) is a run folder as :class:`lwmnav.runs.RunDir` reads it (the model's config,
its weights, its candidates and arrival rule where it has them), plus three files of its own:

* ``recipe.yaml``: how it was trained (the commands, config, seed, steps reached, data, wall
  time and commit), so that anyone can train it again with the project's own commands;
* ``metrics.json``: the numbers measured on it, each saying on what and with which weights;
* ``manifest.json``: the sha256, size and format of every other file.

``pretrained/NAME`` and ``pretrained:NAME`` name one wherever a run folder is read: every
reader goes through :func:`resolve_run` (:class:`lwmnav.runs.RunDir` calls it, and so do the
navigator specs and ``export onnx``, which look at the folder before they build a RunDir).
A folder of that relative path in the working directory wins over ``pretrained/NAME`` (a path
means that path); ``pretrained:NAME`` always means the shipped one. The first time a process
reads a shipped folder its files are checked against the manifest (:func:`verify`): a missing
or altered file is a :class:`PretrainedError` naming the file and what the manifest expected.

Shipped folders are read-only: results of ``eval wm`` / ``eval policy`` on them and labels
made with them go to ``runs/pretrained/NAME/`` under the working directory
(:func:`results_dir`), and ``calibrate arrival`` refuses them (they carry their arrival rule).

This module imports no torch: ``lwmnav pretrained`` lists the models without it. The folders
are written by :mod:`lwmnav.pretrained.build` from the demo's run folders.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import yaml

from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_write_json, file_sha256

#: where the shipped folders live: beside this file, so a wheel carries them as package data
SHIPPED_DIR = Path(__file__).resolve().parent
MANIFEST_FILE = "manifest.json"
RECIPE_FILE = "recipe.yaml"
METRICS_FILE = "metrics.json"
MANIFEST_FORMAT = "lwmnav-pretrained/1"
#: the spellings that name a shipped model: ``pretrained:NAME`` and ``pretrained/NAME``
PREFIX_COLON, PREFIX_FOLDER = "pretrained:", "pretrained"
#: where commands write their results about a shipped model (relative to the working directory)
RESULTS_ROOT = Path("runs") / "pretrained"
#: file suffix → the format the manifest records and :func:`check_format` checks
FORMATS = {".safetensors": "safetensors", ".yaml": "yaml", ".json": "json"}

# Folders whose files this process has checked (a folder is checked once per process).
_VERIFIED: set[Path] = set()


class PretrainedError(LwmnavError, ValueError):
    """A shipped model is unknown, or one of its files is missing, altered or malformed."""


def names(root: Path | None = None) -> list[str]:
    """The shipped models' names (folders with a manifest), sorted."""
    root = SHIPPED_DIR if root is None else root
    return sorted(p.name for p in root.iterdir() if (p / MANIFEST_FILE).is_file()) if root.is_dir() else []


def shipped_name(path: str | Path) -> str | None:
    """The shipped model a path names, or None for a plain path.

    ``pretrained:NAME`` always names one; ``pretrained/NAME`` does unless a folder of that
    relative path exists; any path to a shipped folder itself (``src/lwmnav/pretrained/sim-lwm``)
    does too, so that it is checked as well."""
    text = str(path).strip()
    if text.startswith(PREFIX_COLON):
        return text[len(PREFIX_COLON):].strip("/ ")
    p = Path(text)
    if len(p.parts) == 2 and p.parts[0] == PREFIX_FOLDER and not p.exists():
        return p.parts[1]
    if (SHIPPED_DIR / p.name / MANIFEST_FILE).is_file() and p.exists() and p.resolve() == (SHIPPED_DIR / p.name).resolve():
        return p.name
    return None


def resolve_run(path: str | Path) -> Path:
    """The folder a run-folder argument means: a shipped model's folder, checked against its
    manifest (once per process), for ``pretrained/NAME`` / ``pretrained:NAME``; else the path."""
    name = shipped_name(path)
    if name is None:
        return Path(path)
    folder = SHIPPED_DIR / name
    if not name or not (folder / MANIFEST_FILE).is_file():
        known = ", ".join(names()) or "none (this installation has no shipped models)"
        raise PretrainedError(f"{path}: no shipped model {name!r}; shipped: {known} (`lwmnav pretrained` lists them)")
    verify(folder)
    return folder


def is_shipped(path: str | Path) -> bool:
    """Whether ``path`` (as given, or resolved) is a shipped model's folder."""
    return shipped_name(path) is not None


def run_reference(path: str | Path) -> str:
    """How a file written from a run records that run: ``pretrained:NAME`` for a shipped model
    (its folder lies inside the installed package, which a recorded absolute path would not
    find after a reinstall; the colon form names it from any working directory), else the run
    folder's absolute path."""
    name = shipped_name(path)
    return f"{PREFIX_COLON}{name}" if name is not None else str(Path(path).resolve())


def results_dir(folder: Path) -> Path:
    """Where commands write their results about the shipped model in ``folder``."""
    return RESULTS_ROOT / folder.name


# ---------------------------------------------------------------------------------------
# The manifest: sha256, size and format of every file



def file_format(path: Path) -> str:
    return FORMATS.get(path.suffix, "bytes")


def check_format(path: Path, fmt: str) -> None:
    """That ``path`` parses as ``fmt``: a safetensors header (8-byte length, then JSON naming
    every tensor's dtype, shape and offsets within the file), YAML or JSON."""
    try:
        if fmt == "safetensors":
            data = path.read_bytes()
            (length,) = struct.unpack("<Q", data[:8])
            header = json.loads(data[8:8 + length])
            ends = [t["data_offsets"][1] for k, t in header.items() if k != "__metadata__"]
            if 8 + length + max(ends, default=0) != len(data):
                raise ValueError(f"the header's tensors end at byte {8 + length + max(ends, default=0)}, the file at {len(data)}")
        elif fmt == "yaml":
            yaml.safe_load(path.read_text(encoding="utf-8"))
        elif fmt == "json":
            json.loads(path.read_text(encoding="utf-8"))
    except Exception as exc:  # noqa: BLE001 - whatever the parser raises, the file is not of its format
        raise PretrainedError(f"{path}: not a valid {fmt} file ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def write_manifest(folder: Path) -> dict[str, Any]:
    """``manifest.json`` of every file in ``folder`` but itself (the builder's last step)."""
    files = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST_FILE):
        fmt = file_format(path)
        check_format(path, fmt)
        files[path.relative_to(folder).as_posix()] = {"sha256": file_sha256(path), "bytes": path.stat().st_size, "format": fmt}
    manifest = {"format": MANIFEST_FORMAT, "model": folder.name, "files": files}
    atomic_write_json(folder / MANIFEST_FILE, manifest)
    return manifest


def read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / MANIFEST_FILE
    if not path.is_file():
        raise PretrainedError(f"{path}: missing; every shipped model carries the manifest its files are checked against")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise PretrainedError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT or not isinstance(manifest.get("files"), dict):
        raise PretrainedError(f"{path}: not a manifest of format {MANIFEST_FORMAT!r} with a `files` mapping")
    return manifest


def verify(folder: Path, force: bool = False) -> dict[str, Any]:
    """Check every file the manifest of ``folder`` lists (present, same size, same sha256, of
    its format); → the manifest. Checked once per process unless ``force``."""
    folder = Path(folder).resolve()
    manifest = read_manifest(folder)
    if folder in _VERIFIED and not force:
        return manifest
    restore = ("reinstall lwmnav, or in a checkout restore the shipped files (git checkout -- src/lwmnav/pretrained) "
               "or rebuild them (python -m lwmnav.pretrained.build)")
    for name, want in manifest["files"].items():
        path = folder / name
        if not path.is_file():
            raise PretrainedError(f"{path}: missing; {folder / MANIFEST_FILE} lists it ({want['format']}, {want['bytes']} bytes, "
                                  f"sha256 {want['sha256']}); {restore}")
        size, digest = path.stat().st_size, file_sha256(path)
        if size != want["bytes"] or digest != want["sha256"]:
            raise PretrainedError(f"{path}: altered: {size} bytes, sha256 {digest}; {folder / MANIFEST_FILE} expects {want['bytes']} "
                                  f"bytes, sha256 {want['sha256']}; {restore}")
        check_format(path, want["format"])
    _VERIFIED.add(folder)
    return manifest


def forget_verified() -> None:
    """Check every folder again on its next read (tests that alter a folder)."""
    _VERIFIED.clear()


# ---------------------------------------------------------------------------------------
# `lwmnav pretrained`: the catalogue


def read_entry(name: str, root: Path | None = None) -> dict[str, Any]:
    """One shipped model: its name, folder, size, recipe and metrics."""
    folder = (SHIPPED_DIR if root is None else root) / name
    manifest = read_manifest(folder)
    recipe = yaml.safe_load((folder / RECIPE_FILE).read_text(encoding="utf-8")) if (folder / RECIPE_FILE).is_file() else {}
    metrics = json.loads((folder / METRICS_FILE).read_text(encoding="utf-8")) if (folder / METRICS_FILE).is_file() else {}
    return {"name": name, "folder": str(folder), "bytes": sum(f["bytes"] for f in manifest["files"].values()),
            "files": len(manifest["files"]), "recipe": recipe, "metrics": metrics}


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def metric_lines(metrics: dict[str, Any]) -> list[str]:
    """The measured numbers of one model, one line each (what was measured, on what)."""
    lines = []
    if wm := metrics.get("eval_wm"):
        m = wm["metrics"]
        lines.append(f"eval wm ({wm['on']}, {wm['weights']}): PE {m['pe']:.3f} m (prior {m['pe_prior']:.3f}, shuffled goal "
                     f"{m['pe_shuffled']:.3f}), OE {m['oe'] * 57.29578:.1f}°, ACC3 {_pct(m['acc3'])}, ACC5 {_pct(m['acc5'])}"
                     + (f"; the float32 run: PE {wm['float32']['pe']:.3f} m, ACC3 {_pct(wm['float32']['acc3'])}" if "float32" in wm else ""))
    if ep := metrics.get("eval_policy"):
        m = ep["metrics"]
        lines.append(f"eval policy ({ep['on']}, {ep['weights']}): PE {m['pe']:.3f} m, OE {m['oe'] * 57.29578:.1f}°"
                     + (f"; the float32 run: PE {ep['float32']['pe']:.3f} m" if "float32" in ep else ""))
    if pose := metrics.get("pose"):
        lines.append(f"relative pose ({pose['on']}): {pose['summary']}")
    if arrival := metrics.get("arrival"):
        lines.append(f"arrival ({arrival['signal']}, {arrival['on']}): precision {_pct(arrival['precision'])}, recall "
                     f"{_pct(arrival['recall'])}, AUROC {arrival['auroc']:.3f} within {arrival['radius_m']:g} m")
    if nav := metrics.get("nav"):
        rows = ", ".join(f"{row} SR {_pct(r['sr'])} (SPL {r['spl']:.3f})" for row, r in nav["rows"].items())
        lines.append(f"eval nav ({nav['on']}, {nav['weights']}): {rows}")
    if parity := metrics.get("float16_parity"):
        lines.append(f"float16 storage vs float32 ({parity['inputs']}): {parity['summary']}")
    return lines


def listing(entries: list[dict[str, Any]]) -> str:
    """``lwmnav pretrained``'s text: per model its kind, size, recipe summary and metrics."""
    total = sum(e["bytes"] for e in entries)
    out = [f"{len(entries)} shipped models in {SHIPPED_DIR} ({total / 1e6:.1f} MB); name them as pretrained/NAME "
           "(e.g. planner:pretrained/sim-lwm, --checkpoint pretrained/sim-lwm)", ""]
    for e in entries:
        r = e["recipe"]
        out.append(f"{e['name']}: {r.get('model', '?')} ({e['bytes'] / 1e6:.1f} MB, {e['files']} files, weights {r.get('storage', '?')})")
        training = r.get("training", {})
        if training:
            out.append(f"  trained: `{training.get('command', '?')}`, seed {training.get('seed', '?')}, {training.get('steps', '?')}/"
                       f"{training.get('total_steps', '?')} steps, {training.get('wall_minutes', 0):.1f} min, commit "
                       f"{training.get('commit', '?')}")
        if r.get("data"):
            out.append(f"  data: {r['data']}")
        out += [f"  {line}" for line in metric_lines(e["metrics"])]
        out.append("")
    return "\n".join(out).rstrip() + "\n"


__all__ = ["run_reference", "MANIFEST_FILE", "METRICS_FILE", "PretrainedError", "RECIPE_FILE", "SHIPPED_DIR", "check_format", "forget_verified",
           "is_shipped", "listing", "metric_lines", "names", "read_entry", "read_manifest", "resolve_run", "results_dir",
           "shipped_name", "verify", "write_manifest"]
