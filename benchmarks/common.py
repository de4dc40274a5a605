"""What every benchmark script prints about the machine, and its timing loops."""

from __future__ import annotations

import os
import statistics
import time
from typing import Callable

from lwmnav.machine import cpu_model


def machine_line() -> str:
    import torch

    return f"{cpu_model()}, {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads"


def median_rate(step: Callable[[], object], steps: int, repeats: int, items_per_step: int) -> float:
    """Items per second over ``repeats`` timed runs of ``steps`` calls (after one warm-up call)."""
    step()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        rates.append(steps * items_per_step / (time.perf_counter() - t0))
    return statistics.median(rates)


def plan_ms(model, horizon: int, size: int, runs: int) -> float:
    """Median ms of ``model.plan`` for one observation, one goal and 64 random candidates × ``horizon``."""
    import torch

    obs, goal = torch.randn(3, size, size), torch.randn(3, size, size)
    candidates = torch.randn(64, horizon, 3) * 0.5
    model.plan(obs, goal, candidates)  # warm-up
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        model.plan(obs, goal, candidates)
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def alternate_ms(calls: list[Callable[[], object]], runs: int) -> list[float]:
    """Median ms of each call (after one warm-up call each), timed in turn so that all see the same machine."""
    for call in calls:
        call()
    times: list[list[float]] = [[] for _ in calls]
    for _ in range(runs):
        for call, ts in zip(calls, times):
            t0 = time.perf_counter()
            call()
            ts.append(time.perf_counter() - t0)
    return [1000 * statistics.median(ts) for ts in times]
