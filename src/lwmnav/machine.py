"""The machine and the code a measurement ran on, as results files and benchmark tables record them."""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

#: the checkout the package runs from (src/lwmnav/machine.py → the repository root)
CHECKOUT = Path(__file__).resolve().parents[2]


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name with its family, model and widest vector unit (Linux's
    /proc/cpuinfo), e.g. "AMD EPYC (family 23, model 1, avx2)", else what the platform reports.

    A virtual machine's model name can be as bare as "AMD EPYC": the family and the vector unit
    are what tell a pool's machine types apart, and speeds differ several-fold between them."""
    try:
        fields: dict[str, str] = {}
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if not key.strip():
                break  # the first processor's block is enough
            fields.setdefault(key.strip(), value.strip())
    except OSError:
        fields = {}
    if "model name" not in fields:
        return platform.processor() or platform.machine() or "unknown"
    flags = set(fields.get("flags", "").split())
    vector = next((f for f in ("avx512f", "avx2", "avx", "sse4_2", "asimd") if f in flags), "")
    details = [f"family {fields['cpu family']}" if "cpu family" in fields else "",
               f"model {fields['model']}" if "model" in fields else "", vector]
    details = [d for d in details if d]
    return fields["model name"] + (f" ({', '.join(details)})" if details else "")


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
