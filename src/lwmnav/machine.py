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


def head_commit() -> str:
    """The checked-out commit of the package's checkout (short hash), "" outside a git checkout."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=CHECKOUT, capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


__all__ = ["CHECKOUT", "cpu_model", "head_commit"]
