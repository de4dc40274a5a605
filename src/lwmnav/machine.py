"""The machine and the code a measurement ran on, as results files and benchmark tables record them."""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

#: the checkout the package runs from (src/lwmnav/machine.py → the repository root)
CHECKOUT = Path(__file__).resolve().parents[2]


def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo), else what the platform reports."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


_process_commit: str | None = None


def head_commit() -> str:
    """The commit the package's checkout had checked out when this process first asked (short
    hash), "" outside a git checkout.

    Asked once per process: a long process (the demo, its training stages one after the other)
    runs the code it started with, so a commit made in the checkout meanwhile must not be what a
    later stage records."""
    global _process_commit
    if _process_commit is None:
        try:
            _process_commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=CHECKOUT, capture_output=True, text=True,
                                             timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            _process_commit = ""
    return _process_commit


__all__ = ["CHECKOUT", "cpu_model", "head_commit"]
