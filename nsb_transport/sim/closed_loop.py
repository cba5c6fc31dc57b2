"""The loop's rates and its time rule, shared by every runner (the loop itself is
``nsb_transport.engine``; the scenario schema reads ``LoopRates`` from here, below ``control/``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Times closer than this [s] are the same instant: a tick "at or after" an event time accepts
# the float rounding of times accumulated over a run (~1e-10 s after 10^4 controller periods).
TIME_TOLERANCE_S = 1e-9


def ticks_until(t_s: float, event_s: float, tick_s: float) -> int:
    """Ticks of ``tick_s`` [s] from ``t_s`` to the first tick at or after ``event_s`` [s] (within
    TIME_TOLERANCE_S, the rule of ``engine.Schedule``), at least 1."""
    return max(1, math.ceil((event_s - t_s - TIME_TOLERANCE_S) / tick_s))


@dataclass(frozen=True)
class LoopRates:
    """Rates of the loop stages [Hz]; the physics rate is the testbed's. A scenario's come from
    ``adaptation.rate_hz`` and ``controller.rate_hz`` (``Scenario.rates``).

    adaptation_hz: adaptation stage rate (VI-C: 500 Hz); the physics rate must be a whole
        multiple of it.
    controller_hz: formation controller rate (VI-C: 60 Hz); at most the adaptation rate.
    """

    adaptation_hz: float = 500.0
    controller_hz: float = 60.0

    def __post_init__(self) -> None:
        for name in ("adaptation_hz", "controller_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0 [Hz], got {value!r}")

    def physics_steps_per_adaptation(self, physics_step_s: float) -> int:
        """Physics steps in one adaptation period; raises ValueError if not a whole number."""
        ratio = 1.0 / (self.adaptation_hz * physics_step_s)
        steps = round(ratio)
        if steps < 1 or abs(ratio - steps) > 1e-9:
            raise ValueError(
                f"adaptation_hz = {self.adaptation_hz} must divide the physics rate "
                f"{1.0 / physics_step_s:g} Hz"
            )
        if not 0.0 < self.controller_hz <= self.adaptation_hz:
            raise ValueError(f"controller_hz must be in (0, adaptation_hz], got {self.controller_hz}")
        return steps
