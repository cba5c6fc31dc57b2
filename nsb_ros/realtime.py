"""Real-time mode bookkeeping of the node graph (ROS-free): latency statistics and the watchdog
of a command stream with its fallback (hold the last command, then a safe one)."""

from __future__ import annotations

import math

import numpy as np


class LatencyStats:
    """Latency samples [s] (state published -> servo command received) and their percentiles."""

    def __init__(self) -> None:
        self._samples: list[float] = []

    def add(self, latency_s: float) -> None:
        """One sample [s]."""
        self._samples.append(latency_s)

    def percentiles_ms(self) -> dict[str, float | int | None]:
        """count, p50, p99 and max [ms] (None without samples)."""
        if not self._samples:
            return {"count": 0, "p50": None, "p99": None, "max": None}
        a = np.asarray(self._samples) * 1e3
        return {
            "count": int(a.size),
            "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)),
            "max": float(a.max()),
        }


class CommandWatchdog:
    """A command stream watched against a timeout: ``fresh(t)`` on every command received at
    time t [s]; ``state(t)`` says ``'ok'``, ``'hold'`` (silent for more than ``timeout_s``: keep
    the last command) or ``'safe'`` (silent for more than ``timeout_s + hold_s``: use the safe
    command). Before the first command the stream counts as silent from ``start_s``."""

    def __init__(self, timeout_s: float, hold_s: float, start_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"timeout_s must be a finite number > 0 [s], got {timeout_s!r}")
        if not (math.isfinite(hold_s) and hold_s >= 0.0):
            raise ValueError(f"hold_s must be a finite number >= 0 [s], got {hold_s!r}")
        self.timeout_s = timeout_s
        self.hold_s = hold_s
        self._last_s = start_s

    def fresh(self, t_s: float) -> None:
        """A command arrived at ``t_s`` [s]."""
        self._last_s = t_s

    def state(self, t_s: float) -> str:
        """'ok', 'hold' or 'safe' at ``t_s`` [s]."""
        silent = t_s - self._last_s
        if silent <= self.timeout_s:
            return "ok"
        return "hold" if silent <= self.timeout_s + self.hold_s else "safe"
