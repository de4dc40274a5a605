"""Breakdowns shared by the metrics (design.md §3, §7): means of per-sample values by the goal's
bearing (world-model and policy metrics) and bin membership (also the benchmark's strata).
Torch-free: they take numbers, not models."""

from __future__ import annotations

from typing import Sequence

import numpy as np

#: edges (degrees) of the goal-bearing bins of :func:`by_goal_bearing`: the bearing of the goal
#: position seen from the observation (0 = straight ahead). A 90° camera sees up to 45°.
BEARING_EDGES_DEG = (0.0, 15.0, 45.0, 90.0, 180.0)


def bin_members(values: np.ndarray, bins: Sequence[tuple[float, float]]) -> list[np.ndarray]:
    """Boolean masks of ``values`` inside each bin [lo, hi); the last bin includes its top edge."""
    values = np.asarray(values, dtype=np.float64)
    return [(values >= lo) & ((values <= hi) if k == len(bins) - 1 else (values < hi)) for k, (lo, hi) in enumerate(bins)]


def by_goal_bearing(goals: np.ndarray, values: dict[str, list[float]]) -> list[dict]:
    """Means of per-sample ``values`` by the goal's bearing bin (``BEARING_EDGES_DEG``).

    Where the goal is out of view (or behind), the goal image shares little or nothing
    with the observation and only a model that knows the place can locate it; this shows
    how much of an error comes from those samples. ``goals``: [N, 3] in the observation's
    robot frame. A value that is NaN for a sample (an ACC without its full candidate set) is
    left out of that value's mean; a bin without samples, or without a defined value, has None.
    """
    bearing = np.degrees(np.abs(np.arctan2(goals[:, 1], goals[:, 0])))
    bins = list(zip(BEARING_EDGES_DEG[:-1], BEARING_EDGES_DEG[1:]))
    out = []
    for (lo, hi), k in zip(bins, bin_members(bearing, bins)):
        row = {"bearing_deg": [lo, hi], "samples": int(k.sum())}
        for name, v in values.items():
            row[name] = defined_mean(np.asarray(v, dtype=np.float64)[k])
        out.append(row)
    return out


def defined_mean(values: Sequence[float]) -> float | None:
    """Mean of the non-NaN values; None when there is none (never a number that means nothing)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    return float(v.mean()) if v.size else None


def bearing_table(rows: list[dict], columns: dict[str, str]) -> str:
    """Markdown of :func:`by_goal_bearing` rows; ``columns`` maps a value to its header
    (acc* in %, oe* in degrees, the rest in metres)."""
    lines = ["| goal bearing | samples | " + " | ".join(columns.values()) + " |", "|---" * (2 + len(columns)) + "|"]
    for r in rows:
        cells = []
        for key in columns:
            v = r.get(key)
            if v is None:
                cells.append("—")
            elif key.startswith("acc"):
                cells.append(f"{100 * v:.1f}")
            elif key.startswith("oe"):
                cells.append(f"{np.degrees(v):.1f}")
            else:
                cells.append(f"{v:.3f}")
        lines.append(f"| {r['bearing_deg'][0]:.0f}–{r['bearing_deg'][1]:.0f}° | {r['samples']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


__all__ = ["BEARING_EDGES_DEG", "bearing_table", "bin_members", "by_goal_bearing", "defined_mean"]
