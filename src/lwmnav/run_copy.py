"""Copy a run folder to another place, with the paths it records rewritten (``lwmnav runs copy``).

A run's ``config.yaml`` names its own folder (``train.out``), its dataset and the runs it was
trained from (a world model's ``model.encoder.weights``); its ``summary.json`` and evaluations
name them too. A folder moved by hand still names the old places, and whatever reads those
fields (``--train.resume``, the demo's stages, the build of the shipped models) reads the old
run. The copy rewrites every mention of the source folder as the destination, and each
``--rename OLD=NEW`` likewise, in the run's text files; weights and checkpoints are copied as
they are.

What is copied: every file at the top of the run folder (``.lock`` aside) and its folders, but
``checkpoint.prev/`` (the older checkpoint, a fallback only) and, of a finished run (one with
``summary.json``), ``checkpoint/``: a finished run continues from nothing, its weights are
``model.safetensors``. An unfinished run keeps ``checkpoint/``, so that the copy resumes at the
same step. ``--skip NAME`` leaves more out (``tb`` for the TensorBoard events).
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from lwmnav.errors import LwmnavError
from lwmnav.runs import CHECKPOINT_DIR, CONFIG_FILE, PREVIOUS_CHECKPOINT_DIR, SUMMARY_FILE
from lwmnav.train.run_folder import LOCK_FILE, live_lock_holder

#: the run's files that can record paths, rewritten in the copy
TEXT_SUFFIXES = (".yaml", ".yml", ".json", ".md", ".txt", ".csv")


class RunCopyError(LwmnavError):
    """A run folder cannot be copied as asked; the message says which folder and why."""


@dataclass(frozen=True)
class CopyReport:
    files: int
    rewritten: dict[str, int] = field(default_factory=dict)  # file name → mentions rewritten
    left_out: tuple[str, ...] = ()

    def summary(self, src: str | Path, dst: str | Path) -> str:
        mentions = sum(self.rewritten.values())
        where = ", ".join(f"{name} {n}" for name, n in sorted(self.rewritten.items())) or "none"
        out = f"{src} → {dst}: {self.files} files; {mentions} path mentions rewritten ({where})"
        return out + (f"; left out: {', '.join(self.left_out)}" if self.left_out else "")


def parse_renames(pairs: list[str]) -> list[tuple[str, str]]:
    """``OLD=NEW`` strings as (old, new) pairs; a pair without ``=`` or with an empty side is an error."""
    renames = []
    for pair in pairs:
        old, sep, new = pair.partition("=")
        if not sep or not old.strip() or not new.strip():
            raise RunCopyError(f"--rename {pair!r}: expected OLD=NEW, two folder paths (e.g. runs/ship=runs/ship2)")
        renames.append((old.strip().rstrip("/"), new.strip().rstrip("/")))
    return renames


def _spellings(old: str) -> list[str]:
    """A folder as a run may record it: as given, normalised, absolute, and relative to here."""
    absolute = Path(old).resolve()
    forms = {old, os.path.normpath(old), str(absolute)}
    if absolute.is_relative_to(Path.cwd()):
        forms.add(os.path.relpath(absolute))
    return sorted(forms, key=len, reverse=True)  # the longest first: the absolute form contains the relative


def rewrite_paths(text: str, renames: list[tuple[str, str]]) -> tuple[str, int]:
    """``text`` with each OLD folder (as a whole path: ``runs/ship`` but not ``runs/ship2``) as
    NEW; returns the text and the number of mentions rewritten."""
    total = 0
    for old, new in renames:
        for form in _spellings(old):
            pattern = re.compile(r"(?<![\w.\-/])" + re.escape(form) + r"(?=/|[^\w.\-]|$)")
            text, n = pattern.subn(lambda _m, new=new: new, text)
            total += n
    return text, total


def copy_run(src: str | Path, dst: str | Path, renames: list[tuple[str, str]] = (), skip: tuple[str, ...] = (),
             keep_paths: bool = False, overwrite: bool = False) -> CopyReport:
    """Copy the run folder ``src`` to ``dst`` (see the module's docstring); the copy appears
    whole or not at all."""
    src, dst = Path(src), Path(dst)
    if not (src / CONFIG_FILE).is_file():
        raise RunCopyError(f"{src}: not a run folder (no {CONFIG_FILE})")
    holder = live_lock_holder(src)
    if holder is not None:
        raise RunCopyError(f"{src}: a process is training into it (pid {holder.get('pid')} on {holder.get('host')}, lock file "
                           f"{src / LOCK_FILE}); copy it once that training stopped")
    if dst.resolve() == src.resolve() or src.resolve() in dst.resolve().parents:
        raise RunCopyError(f"{dst}: the copy cannot go into its own source {src}")
    if dst.exists() and not overwrite:
        raise RunCopyError(f"{dst}: exists; pass --overwrite to replace it")
    finished = (src / SUMMARY_FILE).is_file()
    left_out = {LOCK_FILE, PREVIOUS_CHECKPOINT_DIR, *skip} | ({CHECKPOINT_DIR} if finished else set())
    all_renames = [] if keep_paths else [(str(src).rstrip("/"), str(dst).rstrip("/")), *renames]

    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", dir=dst.parent))
    files, rewritten = 0, {}
    try:
        for entry in sorted(src.iterdir()):
            if entry.name in left_out:
                continue
            if entry.is_dir():
                shutil.copytree(entry, tmp / entry.name)
                files += sum(1 for p in (tmp / entry.name).rglob("*") if p.is_file())
                continue
            if entry.suffix in TEXT_SUFFIXES and all_renames:
                text, n = rewrite_paths(entry.read_text(encoding="utf-8"), all_renames)
                (tmp / entry.name).write_text(text, encoding="utf-8")
                if n:
                    rewritten[entry.name] = n
            else:
                shutil.copy2(entry, tmp / entry.name)
            files += 1
        os.chmod(tmp, src.stat().st_mode & 0o7777)  # mkdtemp's folder is private; the copy gets the source's mode
        old = None
        if dst.exists():
            old = dst.with_name(f".{dst.name}.replaced")
            shutil.rmtree(old, ignore_errors=True)
            dst.rename(old)
        tmp.rename(dst)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    present = {p.name for p in src.iterdir()}
    return CopyReport(files, rewritten, tuple(sorted(left_out & present)))
