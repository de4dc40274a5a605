"""The correlation study's tables (``../correlation/table.py``) over runs that sit in other
folders or under other arm names: the runs are linked into one temporary folder as
``PREFIX-ARM-sSEED``, the layout that table code reads. Used by ``long-recipe/table.py``,
``closed-loop-pairs/table.py`` and ``mirror-average/table.py``."""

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


def print_tables(root: Path, arms: tuple[tuple[str, str], ...], prefixes: tuple[str, ...]) -> None:
    """The correlation study's tables of ``arms`` ((arm, folder under ``root`` holding its
    PREFIX-ARM-sN runs), the first the paired comparison's base. A folder missing under ``root``
    (a study's committed records hold its own arm alone) is the long-recipe study's records'."""
    runs = {}
    for arm, folder in arms:
        where = root / folder
        if not where.is_dir():
            where = RESULTS / "long-recipe" / "records" / folder
        for prefix in prefixes:
            runs.update({run.name: run for run in sorted(where.glob(f"{prefix}-{arm}-s[0-9]*"))})
    with linked(runs) as view:  # one folder, as the correlation study's runs sit in one
        correlation_tables(tuple(arm for arm, _ in arms)).main(view)
