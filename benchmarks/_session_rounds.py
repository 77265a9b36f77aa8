"""Timing onnxruntime sessions of crops in interleaved rounds, for ``network_speed.py`` and
``network_candidates.py``: ms per face at batch 1 (40 calls in a row) and 32 (3 calls)."""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

#: (batch, calls in a row) of each timing
BATCHES = ((1, 40), (32, 3))


def time_rounds(sessions: dict[str, tuple[Any, int]], rounds: int) -> dict[str, dict[int, list]]:
    """``{name: {batch: [ms per face, one per round]}}`` for sessions ``{name: (session,
    crop side)}``, every session timed once per round, in turn."""
    times: dict[str, dict[int, list]] = {k: {b: [] for b, _ in BATCHES} for k in sessions}
    for _ in range(rounds):
        for name, (session, side) in sessions.items():
            feed = session.get_inputs()[0].name
            for b, calls in BATCHES:
                x = np.random.default_rng(0).random((b, 3, side, side), np.float32)
                session.run(None, {feed: x})
                t = time.perf_counter()
                for _ in range(calls):
                    session.run(None, {feed: x})
                times[name][b].append((time.perf_counter() - t) / calls / b * 1000)
    return times


def cells(per_round: dict[int, list]) -> list[str]:
    """``best (median)`` per batch, for a table row."""
    return [f"{min(per_round[b]):.2f} ({np.median(per_round[b]):.2f})" for b, _ in BATCHES]


def load_average() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def heading(rounds: int, load_before: str) -> str:
    """The line above a table: the runtime, the cores, the load before and now."""
    import onnxruntime as ort

    return (
        f"onnxruntime {ort.__version__}, {os.cpu_count()} cores; load average {load_before} "
        f"before, {load_average()} after; best (median) of {rounds} rounds\n"
    )
