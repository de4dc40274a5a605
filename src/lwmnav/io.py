"""Atomic file output: a reader never sees a half-written file, a crash leaves the old one.

Outputs get the mode any other new file gets under the process's umask (0644 files and 0755
folders under umask 022): ``mkstemp`` and ``mkdtemp`` make their temporaries private (0600,
0700), and a rename keeps that mode, which would hide datasets, runs and reports from the
colleagues and web servers a shared machine's umask lets read them.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

from lwmnav.errors import LwmnavError


class ArtefactFileError(LwmnavError, ValueError):
    """A saved arrays file (candidates, tokenizer, labels …) is unreadable, of another kind, or incomplete."""


def current_umask() -> int:
    """The process's umask, read without changing it where Linux shows it (``os.umask`` can only
    be read by setting it, briefly changing it for every thread)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def apply_umask_mode(path: Path, directory: bool = False) -> None:
    """Give ``path`` the mode a plain ``open`` / ``mkdir`` would have given it (0666 / 0777 less the umask)."""
    os.chmod(path, (0o777 if directory else 0o666) & ~current_umask())


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # After the caller wrote: some writers (safetensors) replace the file with a private one of their own.
        apply_umask_mode(tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


@contextlib.contextmanager
def atomic_directory(path: Path) -> Iterator[Path]:
    """Yield a temporary directory beside ``path``; it becomes ``path`` only when complete.

    An existing ``path`` is replaced only after the new one is fully written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        apply_umask_mode(tmp, directory=True)
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / path.name)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def file_sha256(path: Path) -> str:
    """sha256 of a file's bytes (hex), read in 1 MiB blocks so a checkpoint never sits in memory twice."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_arrays(path: Path, arrays: dict[str, Any], meta: dict[str, str]) -> None:
    """numpy arrays + string metadata (``meta["kind"]`` says what the file holds) as safetensors."""
    import numpy as np
    from safetensors.numpy import save_file

    with atomic_path(Path(path)) as tmp:
        save_file({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp), metadata=meta)


def load_arrays(path: Path, kind: str, keys: list[str], what: str | None = None) -> tuple[dict[str, Any], dict[str, str]]:
    """Arrays and metadata of a file written by :func:`save_arrays`, checking its kind and keys."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what or kind.replace('_', ' ') + ' file'}")
    try:
        with safe_open(str(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
            arrays = {k: fh.get_tensor(k) for k in fh.keys()}
    except Exception as exc:  # noqa: BLE001
        raise ArtefactFileError(f"{path}: not a readable safetensors file ({exc}); write it again or restore it") from None
    if meta.get("kind") != kind:
        raise ArtefactFileError(f"{path}: holds a {meta.get('kind', 'unknown')!r}, expected a {kind!r}")
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise ArtefactFileError(f"{path}: missing array(s) {missing}")
    return arrays, meta
