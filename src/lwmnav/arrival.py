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


class WatchOnly(ArrivalDecision):
    """Reads the signal with every answer and never says STOP (a navigator spec's
    ``arrival=watch``): the closed-loop rollouts whose traces :func:`choose_rule` replays."""

    def __init__(self, signal: str):
        if signal not in SIGNALS:
            raise ArrivalError(f"arrival watch: `signal` must be one of {list(SIGNALS)}. Got {signal!r}")
        self.rule = None
        self.signal = signal
        self._run = 0

    def update(self, signal: float) -> bool:
        return False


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


def stop_steps(signals: np.ndarray, thresholds: np.ndarray, consecutive: int) -> np.ndarray:
    """Where each rule would have stopped each watched rollout: the first answer at which the
    signal has been ≤ the threshold ``consecutive`` answers in a row, as
    :class:`ArrivalDecision` decides it. ``signals`` float [N, T] (NaN: no reading, past the
    rollout's end or an answer without one), ``thresholds`` [K] → int [N, K], −1 where it never stops."""
    signals = np.asarray(signals, dtype=np.float64)
    thresholds = np.asarray(thresholds, dtype=np.float64)
    if signals.ndim != 2 or thresholds.ndim != 1 or consecutive < 1:
        raise ArrivalError(f"stop_steps needs signals [N, T], thresholds [K] and consecutive ≥ 1; got {list(signals.shape)}, "
                           f"{list(thresholds.shape)}, {consecutive}")
    n, t = signals.shape
    read = np.where(np.isnan(signals), np.inf, signals)
    # the rule fires at answer k when the largest of the last `consecutive` readings is at or below it
    window = np.full((n, t), np.inf)
    for k in range(consecutive - 1, t):
        window[:, k] = read[:, k - consecutive + 1 : k + 1].max(axis=1)
    fires = window[:, :, None] <= thresholds[None, None, :]  # [N, T, K]
    first = fires.argmax(axis=1)
    return np.where(fires.any(axis=1), first, -1)


def _outcomes(signals: np.ndarray, near: np.ndarray, thresholds: np.ndarray, consecutive: int) -> tuple[np.ndarray, np.ndarray]:
    """(stopped, succeeded) bool [N, K] of each rule on watched rollouts, ``near`` [N, T] the
    answers read within the STOP radius."""
    steps = stop_steps(signals, thresholds, consecutive)
    stopped = steps >= 0
    return stopped, stopped & near[np.arange(len(steps))[:, None], np.maximum(steps, 0)]


def _near(distances_m: np.ndarray, radius_m: float) -> np.ndarray:
    return np.nan_to_num(np.asarray(distances_m, dtype=np.float64), nan=np.inf) <= radius_m


def choose_rule(signals: np.ndarray, distances_m: np.ndarray, signal_name: str, radius_m: float = STOP_RADIUS_M,
                consecutive: tuple[int, ...] = (1, 2, 3), quantiles: int = 400, **record: Any) -> ArrivalRule:
    """The rule of most successes on watched closed-loop rollouts (``arrival=watch``).

    ``signals`` [N, T]: the arrival signal of each rollout's answers (NaN where none);
    ``distances_m`` [N, T]: the robot's true distance to the goal where it read each. A
    navigator's motion does not depend on its arrival decision, so each rollout replays exactly
    under every rule: a rule stops rollout n at :func:`stop_steps` and succeeds when the robot
    stood within ``radius_m`` there. The threshold is searched over ``quantiles`` quantiles of
    the readings, for each of ``consecutive``; ties go to the higher STOP precision, then to
    fewer answers in a row, and the threshold is the middle of the best plateau. The calibration
    record holds the chosen rule's SR, STOP precision and early-STOP rate, the ceiling (the share of rollouts that were ever within ``radius_m``
    at an answer) and the SR curve over the threshold for every ``consecutive``.
    """
    signals = np.asarray(signals, dtype=np.float64)
    distances_m = np.asarray(distances_m, dtype=np.float64)
    if signals.shape != distances_m.shape or signals.ndim != 2 or signals.shape[0] == 0:
        raise ArrivalError(f"rule choice needs signals and distances of one shape [rollouts, answers]; got "
                           f"{list(signals.shape)}, {list(distances_m.shape)}")
    finite = signals[np.isfinite(signals)]
    if finite.size == 0:
        raise ArrivalError(f"rule choice: none of the {len(signals)} rollouts has an arrival reading ({signal_name!r})")
    thresholds = np.unique(np.quantile(finite, np.linspace(0.0, 1.0, quantiles + 1)))
    near = _near(distances_m, radius_m)  # [N, T]
    best: tuple | None = None
    curves = {}
    for c in consecutive:
        stopped, success = _outcomes(signals, near, thresholds, c)  # [N, K]
        sr = success.mean(axis=0)
        stops = stopped.sum(axis=0)
        precision = np.where(stops > 0, success.sum(axis=0) / np.maximum(stops, 1), 0.0)
        curves[str(c)] = [{"threshold": float(thresholds[k]), "sr": float(sr[k]), "stop_precision": float(precision[k])}
                          for k in range(0, len(thresholds), max(1, len(thresholds) // 40))]
        top = np.flatnonzero((sr == sr.max()) & (precision == precision[sr == sr.max()].max()))
        k = int(top[len(top) // 2])  # the middle of the best plateau: a rule not on the edge of a worse one
        key = (float(sr[k]), float(precision[k]), -c)
        if best is None or key > best[0]:
            best = (key, c, k, float(stopped[:, k].mean()), float((stopped[:, k] & ~success[:, k]).mean()))
    (sr_k, precision_k, _), c, k, stop_rate, early = best
    calibration = {
        "source": "episodes", "rollouts": int(len(signals)), "radius_m": radius_m, "sr": sr_k, "stop_precision": precision_k,
        "stop_rate": stop_rate, "early_stop_rate": early, "ceiling_sr": float(near.any(axis=1).mean()),
        "thresholds_searched": int(len(thresholds)), "sr_by_threshold": curves, **record,
    }
    return ArrivalRule(signal_name, float(thresholds[k]), int(c), calibration)


def replay_successes(rule: ArrivalRule, signals: np.ndarray, distances_m: np.ndarray, radius_m: float = STOP_RADIUS_M) -> np.ndarray:
    """Whether ``rule`` would have succeeded on each watched rollout: bool [N], in the rollouts'
    order (rules replayed on the same rollouts pair episode by episode)."""
    return _outcomes(signals, _near(distances_m, radius_m), np.array([rule.threshold]), rule.consecutive)[1][:, 0]


def replay_rule(rule: ArrivalRule, signals: np.ndarray, distances_m: np.ndarray, radius_m: float = STOP_RADIUS_M) -> dict[str, float]:
    """SR, STOP precision and early-STOP rate that ``rule`` would have had on watched rollouts."""
    stopped, success = (a[:, 0] for a in _outcomes(signals, _near(distances_m, radius_m), np.array([rule.threshold]), rule.consecutive))
    return {"sr": float(success.mean()), "stop_precision": float(success.sum() / stopped.sum()) if stopped.any() else 0.0,
            "stop_rate": float(stopped.mean()), "early_stop_rate": float((stopped & ~success).mean())}


def rule_path(run_dir: str | Path) -> Path:
    # pretrained/NAME: the shipped model's own rule (its folder checked, lwmnav.pretrained), for
    # the readers that name the run folder as given (label --stop, the navigator specs)
    return resolve_run(run_dir) / ARRIVAL_FILE


def scoring_of(model: object) -> dict[str, Any]:
    """What a model's arrival signal depends on beyond its weights, recorded with a rule it
    calibrates: an LWM's ``mirror_average`` (both views averaged shift standing still's score)."""
    cfg = getattr(model, "cfg", None)
    return {"mirror_average": bool(cfg.mirror_average)} if hasattr(cfg, "mirror_average") else {}


def _check_scoring(rule: ArrivalRule, model: object, run_dir: str | Path) -> None:
    """Refuse a rule calibrated on the model scoring otherwise than it does now (a rule written
    before the setting was recorded was calibrated without mirror averaging)."""
    for key, now in scoring_of(model).items():
        then = rule.calibration.get(key, False)
        if then != now:
            raise ArrivalError(f"{rule_path(run_dir)}: calibrated with {key} {str(then).lower()}, and the model now scores with "
                               f"{key} {str(now).lower()} ({Path(run_dir) / 'world_model.yaml'}); rerun `lwmnav calibrate arrival --run {run_dir}`")


def write_rule(run_dir: str | Path, rule: ArrivalRule) -> Path:
    path = rule_path(run_dir)
    atomic_write_json(path, asdict(rule))
    return path


def rule_from_dict(data: dict[str, Any]) -> ArrivalRule:
    """An :class:`ArrivalRule` from what :func:`write_rule` wrote (an ``arrival.json``'s content)."""
    return ArrivalRule(signal=data["signal"], threshold=float(data["threshold"]), consecutive=int(data.get("consecutive", 1)),
                       calibration=dict(data.get("calibration") or {}))


def read_rule(run_dir: str | Path, signal: str, model: object | None = None) -> ArrivalRule | None:
    """The run folder's arrival rule, None when it has none; a file for another signal, or an
    unreadable one, is an :class:`ArrivalError` naming it. With the run's ``model`` a rule
    calibrated on it scoring otherwise than it does now (:func:`scoring_of`) is one too."""
    path = rule_path(run_dir)
    if not path.is_file():
        return None
    try:
        rule = rule_from_dict(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArrivalError(f"{path}: not a readable arrival rule ({type(exc).__name__}: {exc}); "
                           "rerun `lwmnav calibrate arrival` for this run") from None
    if rule.signal != signal:
        raise ArrivalError(f"{path}: an arrival rule on {rule.signal!r}; this model's navigator reads {signal!r}")
    if model is not None:
        _check_scoring(rule, model, run_dir)
    return rule


__all__ = ["ARRIVAL_FILE", "ArrivalDecision", "ArrivalError", "ArrivalRule", "STOP_RADIUS_M", "TARGET_PRECISION", "WatchOnly",
           "choose_rule", "replay_rule", "replay_successes", "rule_from_dict", "stop_steps",
           "auroc", "calibrate", "read_rule", "rule_path", "scoring_of", "write_rule"]
