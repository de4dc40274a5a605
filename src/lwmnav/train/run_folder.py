"""A run folder holds one run, trained by one process at a time: the errors that say why a
command refuses one, and the lock a training process holds on it (``RUN/.lock``).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path

from lwmnav.errors import LwmnavError


class RunFolderError(LwmnavError):
    """A run folder holds a run this command would replace, or one resume cannot continue as asked."""


class RunLockedError(RunFolderError):
    """Another live process is training into the same run folder."""


LOCK_FILE = ".lock"


@contextlib.contextmanager
def run_lock(out: Path, enabled: bool = True):
    """Hold ``out/.lock`` while training: a second process training into the same folder is
    refused at start, naming the holder. The file records the holder's pid and host; a lock
    whose process is gone (killed, crashed) is taken over, so a dead run never leaves the
    folder stuck."""
    if not enabled:
        yield
        return
    import socket

    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_FILE
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _lock_holder(path)
            if holder is not None and _alive(holder):
                raise RunLockedError(f"{out}: another process is training into this folder (pid {holder.get('pid')} on "
                                     f"{holder.get('host')}, since {holder.get('started')}; lock file {path}); wait for it "
                                     "or give this run another --train.out") from None
            path.unlink(missing_ok=True)  # its holder is gone: take it over
            continue
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        break
    else:
        raise RunLockedError(f"{out}: could not take the lock file {path}")
    try:
        yield
    finally:
        if (_lock_holder(path) or {}).get("pid") == me["pid"]:
            path.unlink(missing_ok=True)


def _lock_holder(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _alive(holder: dict) -> bool:
    """Whether the lock's process still runs (a lock from another host is taken as alive)."""
    import socket

    if holder.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(holder["pid"]), 0)
    except (ProcessLookupError, KeyError, TypeError, ValueError):
        return False
    except PermissionError:
        return True
    return True


__all__ = ["LOCK_FILE", "RunFolderError", "RunLockedError", "run_lock"]
