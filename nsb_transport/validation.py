"""Checks shared by the parameter sets: one clear ValueError naming the parameter and its unit."""

from __future__ import annotations

import math


def require_positive(value: float, name: str, unit: str) -> None:
    """Raise ValueError unless value is a finite number > 0 [unit]."""
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0 [{unit}], got {value!r}")


def require_non_negative(value: float, name: str, unit: str) -> None:
    """Raise ValueError unless value is a finite number >= 0 [unit]."""
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0 [{unit}], got {value!r}")
