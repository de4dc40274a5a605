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
def terminate_as_interrupt():
    """While training, SIGTERM (``kill``, a batch scheduler's preemption, ``timeout``) ends the run as
    Ctrl-C does: a KeyboardInterrupt, so the trainer writes a checkpoint of the steps done (when the
    model and optimiser agree) and the lock is given back, instead of the process dying where it
    stands. Only the main thread can take signals; elsewhere this does nothing."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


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
    deadline = time.monotonic() + 10.0
    while not _create_with(path, me):
        holder = _lock_holder(path)
        if holder is None and _age_s(path) < 2.0 and time.monotonic() < deadline:
            time.sleep(0.05)  # being written by a starter without hard links (the fallback below): read it again
            continue
        if holder is not None and _alive(holder):
            raise RunLockedError(f"{out}: another process is training into this folder (pid {holder.get('pid')} on "
                                 f"{holder.get('host')}, since {holder.get('started')}; lock file {path}); wait for it "
                                 "or give this run another --train.out") from None
        if time.monotonic() > deadline:
            raise RunLockedError(f"{out}: could not take the lock file {path} within 10 s")
        _remove_if(path, holder)  # a holder that is gone; if another starter took over meanwhile, the next turn names it
    try:
        yield
    finally:
        if (_lock_holder(path) or {}).get("pid") == me["pid"]:
            path.unlink(missing_ok=True)


def _create_with(path: Path, record: dict) -> bool:
    """Create ``path`` holding ``record``, or return False when it exists. The file appears
    with its content (written aside, then hard-linked: a link fails when the name exists), so a
    second starter never reads a lock that is still empty and takes it for a dead one."""
    aside = path.with_name(f"{path.name}.{os.getpid()}.{time.monotonic_ns()}")
    aside.write_text(json.dumps(record))
    try:
        os.link(aside, path)
        return True
    except FileExistsError:
        return False
    except OSError:  # a file system without hard links: exclusive create, then write
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        with os.fdopen(fd, "w") as fh:
            json.dump(record, fh)
        return True
    finally:
        aside.unlink(missing_ok=True)


def _remove_if(path: Path, judged: dict | None) -> bool:
    """Remove the lock whose holder was judged gone, unless another starter replaced it since
    (then put back, and False): the name is moved aside first, so that what is removed is read."""
    aside = path.with_name(f"{path.name}.stale.{os.getpid()}")
    try:
        os.replace(path, aside)
    except FileNotFoundError:
        return True  # someone else removed it: try to create it again
    if _lock_holder(aside) == judged:
        aside.unlink(missing_ok=True)
        return True
    try:
        os.link(aside, path)  # a fresh lock, taken while we judged the old one: give it back
    except OSError:
        pass
    aside.unlink(missing_ok=True)
    return False


def _age_s(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return 0.0


def live_lock_holder(out: Path) -> dict | None:
    """The lock record (pid, host, started) of the process training into ``out``, or None when
    no live process holds it."""
    holder = _lock_holder(Path(out) / LOCK_FILE)
    return holder if holder is not None and _alive(holder) else None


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


__all__ = ["LOCK_FILE", "RunFolderError", "RunLockedError", "live_lock_holder", "run_lock", "terminate_as_interrupt"]
