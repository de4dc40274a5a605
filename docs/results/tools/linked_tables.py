"""The correlation study's tables (``../correlation/table.py``) over runs that sit in other
folders or under other arm names: the runs are linked into one temporary folder as
``PREFIX-ARM-sSEED``, the layout that table code reads. Used by ``long-recipe/table.py`` and
``closed-loop-pairs/table.py``."""

from __future__ import annotations

import contextlib
import importlib.util
import tempfile
from pathlib import Path
from typing import Iterator

RESULTS = Path(__file__).resolve().parents[1]


def correlation_tables(arms: tuple[str, ...]):
    """The correlation study's table module, reading ``arms`` (the first is the paired comparison's base)."""
    spec = importlib.util.spec_from_file_location("correlation_table", RESULTS / "correlation" / "table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.ARMS = arms
    return module


@contextlib.contextmanager
def linked(runs: dict[str, Path]) -> Iterator[Path]:
    """A temporary folder holding a link named each key of ``runs`` to its run folder."""
    with tempfile.TemporaryDirectory() as tmp:
        for name, run in runs.items():
            (Path(tmp) / name).symlink_to(run.resolve(), target_is_directory=True)
        yield Path(tmp)
