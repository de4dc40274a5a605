"""Resuming a benchmark run (``eval nav``, the demo's benchmark) from the worlds it finished.

A benchmark of many navigators on 200 episodes runs for most of an hour on a CPU. Each world
it finishes (every navigator on that world's episodes) is written to ``OUT/partial/`` at once;
a run started again into the same folder with the same episodes, rules and models reads those
worlds back and runs only the rest. What "the same" means is the run's key: its config (less
the fields that do not change an episode's outcome: worker count, progress bar, output folder,
maps), the navigators' names and specs, and a checksum of every file at the top of each folder
or file a spec names (weights, arrival rules, candidates; not evaluation reports). A folder left
by another key is set aside as ``partial.stale-N`` with a warning, never mixed in. Episodes are independent of the
order worlds run in (each episode seeds its own streams), so a resumed run gives the records an
unbroken one gives; ``nav.json`` names the worlds read back and the commits they ran at. The
folder is removed once ``nav.json`` is written.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lwmnav.config import to_dict
from lwmnav.errors import LwmnavError
from lwmnav.eval.nav_metrics import EpisodeRecord
from lwmnav.io import atomic_write_json, file_sha256
from lwmnav.machine import head_commit
from lwmnav.navigate.specs import named_paths
from lwmnav.progress import warn

PARTIAL_DIR = "partial"
KEY_FILE = "key.json"
#: config fields that change no episode's outcome
UNKEYED_FIELDS = ("workers", "progress", "out", "maps")


def is_report(path: Path) -> bool:
    """An evaluation's report in a run folder (``eval_*.json|md``, other Markdown): written beside
    the weights by later commands, read by no navigator, so evaluating a run keeps its key."""
    return path.suffix == ".md" or path.name.startswith("eval_")


def spec_files(spec: str) -> dict[str, str]:
    """sha256 of each file a navigator spec names, and of the files at the top of each folder it
    names (a run folder's weights, candidates, arrival rule; not its checkpoints, logs or
    evaluation reports)."""
    try:
        paths = named_paths(spec)
    except LwmnavError:  # a spec that names no model; building the navigator says what is wrong
        return {}
    found: dict[str, str] = {}
    for path in paths:
        if not path.exists():
            continue
        files = sorted(p for p in path.iterdir() if p.is_file() and not is_report(p)) if path.is_dir() else [path]
        for f in files:
            found[str(f)] = file_sha256(f)
    return found


def run_key(cfg: Any, specs: Mapping[str, str] | None, names: list[str]) -> dict[str, Any]:
    config = {k: v for k, v in to_dict(cfg).items() if k not in UNKEYED_FIELDS}
    specs = dict(specs or {})
    return {"config": config, "navigators": names, "specs": specs,
            "files": {name: spec_files(spec) for name, spec in specs.items()}}


class PartialRun:
    """The finished worlds of one benchmark run in ``out/partial/``."""

    def __init__(self, out: Path, cfg: Any, specs: Mapping[str, str] | None, names: list[str]):
        self.folder = out / PARTIAL_DIR
        # without specs (navigators built in code) nothing says the models are the same ones: no resuming
        self.enabled = specs is not None and set(specs) == set(names)
        self.key = run_key(cfg, specs, names) if self.enabled else None
        self.resumed: dict[int, str] = {}  # world → commit it ran at
        self.commit = head_commit() if self.enabled else ""  # the commit this process started on, as the trainer records it

    def _world_file(self, w: int) -> Path:
        return self.folder / f"world-{w:03d}.json"

    def load(self) -> dict[int, dict[str, dict[int, EpisodeRecord]]]:
        """The worlds finished by an earlier start with this key: world → name → {episode: record}."""
        if not self.enabled or not self.folder.is_dir():
            return {}
        key_file = self.folder / KEY_FILE
        try:
            same = json.loads(key_file.read_text()) == json.loads(json.dumps(self.key))
        except (OSError, ValueError):
            same = False
        if not same:
            n = 0
            while (aside := self.folder.with_name(f"{PARTIAL_DIR}.stale-{n}")).exists():
                n += 1
            self.folder.rename(aside)
            warn(f"{self.folder}: left by a benchmark run of other episodes, rules or models; set aside as {aside}, "
                 "not read (this run starts from its first world)")
            return {}
        worlds: dict[int, dict[str, dict[int, EpisodeRecord]]] = {}
        for path in sorted(self.folder.glob("world-*.json")):
            saved = json.loads(path.read_text())
            w = int(saved["world"])
            worlds[w] = {name: {int(k): EpisodeRecord.from_json(r) for k, r in by_episode.items()}
                         for name, by_episode in saved["records"].items()}
            self.resumed[w] = saved["commit"]
        if worlds:
            print(f"eval nav: {len(worlds)} world(s) read back from {self.folder} (an earlier start of this run)", flush=True)
        return worlds

    def save(self, w: int, records: Mapping[str, Mapping[int, EpisodeRecord]]) -> None:
        if not self.enabled:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        if not (self.folder / KEY_FILE).is_file():
            atomic_write_json(self.folder / KEY_FILE, self.key)
        atomic_write_json(self._world_file(w), {
            "world": w, "commit": self.commit,
            "records": {name: {str(k): dataclasses.asdict(r) for k, r in by_episode.items()} for name, by_episode in records.items()}})

    def record(self) -> dict[str, Any]:
        """What nav.json says about the worlds read back: ``{"resumed": …}``, or nothing for a run
        that was not resumed."""
        if not self.resumed:
            return {}
        return {"resumed": {"worlds": sorted(self.resumed), "commits": sorted(set(self.resumed.values()))}}

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)
