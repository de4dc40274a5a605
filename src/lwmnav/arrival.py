"""Arrival decisions: when a navigator says STOP (torch-free).

Every learned navigator reads a distance-like signal from its own model, lower when the goal
is nearer (``docs/design.md``, "Arrival decisions"):

* the LWM planner: the world model's compatibility of standing still, read as a distance,
  exp(−C) of the all-zero candidate (C is trained to −log(d + ε), so exp(−C) ≈ d + ε);
* BC and NoMaD: their temporal-distance head (ViNT's and NoMaD's ``dist_pred_net``), in
  keyframes;
* the LWM token policy decides itself: a STOP token (an empty sequence).

An :class:`ArrivalRule` thresholds that signal: STOP once it is at or below ``threshold`` for
``consecutive`` answers in a row. :func:`calibrate` picks the threshold on the test split's
(observation, goal) pairs, never on the benchmark's episodes: the largest one whose STOPs are
within ``radius_m`` of the goal with at least ``target_precision``. It is written beside the
model as ``arrival.json`` (:func:`write_rule`) and read by the navigator (:func:`read_rule`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_write_json
from lwmnav.pretrained import resolve_run

ARRIVAL_FILE = "arrival.json"
#: the benchmark's STOP radius and the precision an arrival decision is calibrated to
STOP_RADIUS_M = 1.0
TARGET_PRECISION = 0.9
SIGNALS = ("still_compatibility", "distance_head")


class ArrivalError(LwmnavError, ValueError):
    """An arrival file is unreadable or does not fit the model beside it."""


@dataclass(frozen=True)
class ArrivalRule:
    """STOP when ``signal`` ≤ ``threshold`` for ``consecutive`` answers in a row.

    ``calibration`` records how the threshold was chosen and what it measured on the
    calibration pairs (pairs, precision, recall, AUROC, the split, the gaps).
    """

    signal: str
    threshold: float
    consecutive: int = 1
    calibration: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.signal not in SIGNALS:
            raise ArrivalError(f"arrival rule: `signal` must be one of {list(SIGNALS)}. Got {self.signal!r}")
        if not np.isfinite(self.threshold):
            raise ArrivalError(f"arrival rule: `threshold` must be a finite number. Got {self.threshold!r}")
        if int(self.consecutive) < 1:
            raise ArrivalError(f"arrival rule: `consecutive` must be ≥ 1. Got {self.consecutive}")


class ArrivalDecision:
    """The running decision of one navigator: :meth:`update` with each answer's signal."""

    def __init__(self, rule: ArrivalRule):
        self.rule = rule
        self._run = 0

    def reset(self) -> None:
        self._run = 0

    def update(self, signal: float) -> bool:
        """True (STOP) once the signal has been at or below the threshold ``consecutive`` times in a row."""
        self._run = self._run + 1 if signal <= self.rule.threshold else 0
        return self._run >= self.rule.consecutive


def auroc(scores: np.ndarray, positive: np.ndarray) -> float | None:
    """Area under the ROC curve of ``scores`` (higher: more likely positive); None with one class."""
    positive = np.asarray(positive, dtype=bool)
    if positive.all() or not positive.any():
        return None
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(positive, np.asarray(scores, dtype=np.float64)))


def calibrate(signal: np.ndarray, distance_m: np.ndarray, signal_name: str, radius_m: float = STOP_RADIUS_M,
              target_precision: float = TARGET_PRECISION, consecutive: int = 1, **record: Any) -> ArrivalRule:
    """The arrival rule for ``signal`` (lower: nearer) against the pairs' true ``distance_m``.

    The threshold is the largest signal value at which the pairs at or below it are within
    ``radius_m`` with precision ≥ ``target_precision`` (the most recall at that precision).
    When no threshold reaches it, the one of highest precision is taken, and the record says
    so (``reached`` false). ``record`` adds fields to the calibration record.
    """
    signal = np.asarray(signal, dtype=np.float64)
    distance_m = np.asarray(distance_m, dtype=np.float64)
    if signal.shape != distance_m.shape or signal.ndim != 1 or len(signal) == 0:
        raise ArrivalError(f"calibration needs one signal per pair; got {list(signal.shape)} signals, {list(distance_m.shape)} distances")
    near = distance_m <= radius_m
    if not near.any():
        raise ArrivalError(f"calibration: none of the {len(signal)} pairs is within {radius_m:g} m of its goal")
    order = np.argsort(signal, kind="stable")
    sorted_signal, sorted_near = signal[order], near[order]
    hits = np.cumsum(sorted_near)
    precision = hits / np.arange(1, len(signal) + 1)
    # a threshold sits at the last of a run of equal signal values
    last = np.r_[sorted_signal[1:] != sorted_signal[:-1], True]
    candidates = np.flatnonzero(last)
    good = candidates[precision[candidates] >= target_precision]
    reached = len(good) > 0
    k = int(good[-1]) if reached else int(candidates[np.argmax(precision[candidates])])
    calibration = {
        "pairs": int(len(signal)), "near_pairs": int(near.sum()), "radius_m": radius_m, "target_precision": target_precision,
        "reached": bool(reached), "precision": float(precision[k]), "recall": float(hits[k] / near.sum()),
        "auroc": auroc(-signal, near), **record,
    }
    return ArrivalRule(signal_name, float(sorted_signal[k]), int(consecutive), calibration)


def rule_path(run_dir: str | Path) -> Path:
    # pretrained/NAME: the shipped model's own rule (its folder checked, lwmnav.pretrained), for
    # the readers that name the run folder as given (label --stop, the navigator specs)
    return resolve_run(run_dir) / ARRIVAL_FILE


def write_rule(run_dir: str | Path, rule: ArrivalRule) -> Path:
    path = rule_path(run_dir)
    atomic_write_json(path, asdict(rule))
    return path


def read_rule(run_dir: str | Path, signal: str) -> ArrivalRule | None:
    """The run folder's arrival rule, None when it has none; a file for another signal, or an
    unreadable one, is an :class:`ArrivalError` naming it."""
    path = rule_path(run_dir)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        rule = ArrivalRule(signal=data["signal"], threshold=float(data["threshold"]), consecutive=int(data.get("consecutive", 1)),
                           calibration=dict(data.get("calibration") or {}))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArrivalError(f"{path}: not a readable arrival rule ({type(exc).__name__}: {exc}); "
                           "rerun `lwmnav calibrate arrival` for this run") from None
    if rule.signal != signal:
        raise ArrivalError(f"{path}: an arrival rule on {rule.signal!r}; this model's navigator reads {signal!r}")
    return rule


__all__ = ["ARRIVAL_FILE", "ArrivalDecision", "ArrivalError", "ArrivalRule", "STOP_RADIUS_M", "TARGET_PRECISION",
           "auroc", "calibrate", "read_rule", "rule_path", "write_rule"]
