"""Wind as a uniform air velocity that varies in time.

The paper's wind (Section VII) is a constant 8.5 m/s toward -x and -y switched on at t = 150 s:
``ConstantWind.toward((-1, -1, 0), 8.5, start_s=150)``. Gusts are added by summing models
(``WindSum``); the testbed samples the model once per physics step and feeds the same air
velocity to the helicopters (airspeed) and to the cables and payload (drag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


class WindModel(Protocol):
    """Anything that gives the air velocity [m/s, ENU] at a time [s]."""

    def velocity_enu(self, t_s: float) -> np.ndarray: ...


def sample_wind(model: WindModel, times_s: np.ndarray) -> np.ndarray:
    """Air velocities (k, 3) [m/s, ENU] at times (k,) [s]: the model's vectorised
    ``velocity_series`` when it has one, else one ``velocity_enu`` call per time."""
    series = getattr(model, "velocity_series", None)
    if series is not None:
        return series(times_s)
    return np.array([model.velocity_enu(float(t)) for t in times_s]).reshape(-1, 3)


def _vector3(value: object, name: str) -> np.ndarray:
    vec = np.asarray(value, dtype=float)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise ValueError(f"{name} must be 3 finite numbers [m/s], got {value!r}")
    return vec


@dataclass(frozen=True)
class NoWind:
    """Still air."""

    def velocity_enu(self, t_s: float) -> np.ndarray:
        """Air velocity [m/s, ENU]: always zero."""
        return np.zeros(3)

    def velocity_series(self, times_s: np.ndarray) -> np.ndarray:
        """Air velocities (k, 3) [m/s, ENU] at times (k,) [s]."""
        return np.zeros((len(times_s), 3))


@dataclass(frozen=True)
class ConstantWind:
    """Constant air velocity ``velocity_m_s`` [m/s, ENU] blowing for start_s <= t < end_s [s]."""

    velocity_m_s: tuple[float, float, float]
    start_s: float = 0.0
    end_s: float = math.inf

    def __post_init__(self) -> None:
        _vector3(self.velocity_m_s, "wind velocity_m_s")
        if not self.end_s > self.start_s:
            raise ValueError(f"wind end_s ({self.end_s} s) must be after start_s ({self.start_s} s)")

    @classmethod
    def toward(
        cls,
        direction: tuple[float, float, float],
        speed_m_s: float,
        start_s: float = 0.0,
        end_s: float = math.inf,
    ) -> ConstantWind:
        """Wind of ``speed_m_s`` [m/s] blowing toward ``direction`` (ENU, any length)."""
        unit = _vector3(direction, "wind direction")
        norm = float(np.linalg.norm(unit))
        if norm == 0.0:
            raise ValueError("wind direction must not be the zero vector")
        if speed_m_s < 0.0:
            raise ValueError(f"wind speed_m_s must be >= 0, got {speed_m_s}")
        velocity = unit / norm * speed_m_s
        return cls((float(velocity[0]), float(velocity[1]), float(velocity[2])), start_s, end_s)

    def velocity_enu(self, t_s: float) -> np.ndarray:
        """Air velocity [m/s, ENU] at time t_s [s]."""
        if self.start_s <= t_s < self.end_s:
            return np.asarray(self.velocity_m_s, dtype=float)
        return np.zeros(3)

    def velocity_series(self, times_s: np.ndarray) -> np.ndarray:
        """Air velocities (k, 3) [m/s, ENU] at times (k,) [s]."""
        t = np.asarray(times_s, dtype=float)
        on = (t >= self.start_s) & (t < self.end_s)
        return on[:, None] * np.asarray(self.velocity_m_s, dtype=float)


@dataclass(frozen=True)
class DiscreteGust:
    """A '1 - cos' discrete gust (the shape of MIL-F-8785C): peak air velocity ``peak_m_s``
    [m/s, ENU] reached half-way through a gust of ``duration_s`` [s] starting at ``start_s`` [s]."""

    peak_m_s: tuple[float, float, float]
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        _vector3(self.peak_m_s, "gust peak_m_s")
        if not self.duration_s > 0.0:
            raise ValueError(f"gust duration_s must be > 0, got {self.duration_s}")

    def velocity_enu(self, t_s: float) -> np.ndarray:
        """Air velocity [m/s, ENU] at time t_s [s]."""
        phase = (t_s - self.start_s) / self.duration_s
        if not 0.0 <= phase <= 1.0:
            return np.zeros(3)
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * phase)) * np.asarray(self.peak_m_s, dtype=float)

    def velocity_series(self, times_s: np.ndarray) -> np.ndarray:
        """Air velocities (k, 3) [m/s, ENU] at times (k,) [s]."""
        phase = (np.asarray(times_s, dtype=float) - self.start_s) / self.duration_s
        shape = np.where((phase >= 0.0) & (phase <= 1.0), 0.5 * (1.0 - np.cos(2.0 * math.pi * phase)), 0.0)
        return shape[:, None] * np.asarray(self.peak_m_s, dtype=float)


@dataclass(frozen=True)
class WindSum:
    """Superposition of wind models (a mean wind plus gusts)."""

    parts: tuple[WindModel, ...] = field(default_factory=tuple)

    def velocity_enu(self, t_s: float) -> np.ndarray:
        """Air velocity [m/s, ENU] at time t_s [s]: the sum of the parts."""
        total = np.zeros(3)
        for part in self.parts:
            total += part.velocity_enu(t_s)
        return total

    def velocity_series(self, times_s: np.ndarray) -> np.ndarray:
        """Air velocities (k, 3) [m/s, ENU] at times (k,) [s]: the sum of the parts."""
        total = np.zeros((len(times_s), 3))
        for part in self.parts:
            total += sample_wind(part, times_s)
        return total
