"""Distributions of a sweep family: what one sampled value is drawn from.

A value in a family file is either a constant (any YAML value) or a mapping with one
distribution key (reference in ``scenarios/sweeps/README.md``)::

    {uniform: [low, high]}                      float, low <= x < high
    {normal: [mean, std], clip: [low, high]}    float; ``clip`` optional, values clipped into it
    {choice: [a, b, ...], weights: [...]}       one of the options; ``weights`` optional
    {integer: [low, high]}                      int, low <= k <= high (both ends included)

``parse_distribution`` checks the spec and raises ``DistributionSpecError`` naming what is wrong.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

DISTRIBUTION_KEYS = ("uniform", "normal", "choice", "integer")


class DistributionSpecError(ValueError):
    """A distribution spec that cannot be used; the message says why (the caller adds the key)."""


class Distribution(Protocol):
    """Something one value is drawn from."""

    def draw(self, rng: np.random.Generator) -> Any:
        """One value, drawn with ``rng`` (plain Python types, ready for YAML)."""
        ...


@dataclass(frozen=True)
class Fixed:
    """A constant: every sample gets (a copy of) ``value``."""

    value: Any

    def draw(self, rng: np.random.Generator) -> Any:
        return copy.deepcopy(self.value)


@dataclass(frozen=True)
class Uniform:
    """Uniform on [low_value, high_value)."""

    low_value: float
    high_value: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low_value, self.high_value))


@dataclass(frozen=True)
class Normal:
    """Normal with ``mean_value`` and ``std_value``, clipped into [clip_low, clip_high]."""

    mean_value: float
    std_value: float
    clip_low: float = -math.inf
    clip_high: float = math.inf

    def draw(self, rng: np.random.Generator) -> float:
        return float(np.clip(rng.normal(self.mean_value, self.std_value), self.clip_low, self.clip_high))


@dataclass(frozen=True)
class Choice:
    """One of ``options`` with probabilities ``weights`` (normalised; None: equal)."""

    options: tuple[Any, ...]
    weights: tuple[float, ...] | None = None

    def draw(self, rng: np.random.Generator) -> Any:
        index = int(rng.choice(len(self.options), p=self.weights))
        return copy.deepcopy(self.options[index])


@dataclass(frozen=True)
class IntegerRange:
    """Integer uniform on low_value..high_value, both included."""

    low_value: int
    high_value: int

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.low_value, self.high_value, endpoint=True))


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _pair(value: Any, what: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value)):
        raise DistributionSpecError(f"{what} needs a list of two finite numbers, got {value!r}")
    return float(value[0]), float(value[1])


def parse_distribution(spec: Any) -> Distribution:
    """The distribution a family value ``spec`` describes (a constant unless it is a mapping
    with one of ``DISTRIBUTION_KEYS``)."""
    if not (isinstance(spec, dict) and set(spec) & set(DISTRIBUTION_KEYS)):
        return Fixed(spec)
    kinds = [k for k in DISTRIBUTION_KEYS if k in spec]
    if len(kinds) > 1:
        raise DistributionSpecError(f"give one distribution, got {', '.join(kinds)}")
    kind = kinds[0]
    allowed = {"normal": {"normal", "clip"}, "choice": {"choice", "weights"}}.get(kind, {kind})
    extra = sorted(set(spec) - allowed)
    if extra:
        raise DistributionSpecError(f"unknown key {extra[0]!r} for a {kind} distribution")
    if kind == "uniform":
        low, high = _pair(spec["uniform"], "uniform")
        if not low <= high:
            raise DistributionSpecError(f"uniform needs low <= high, got [{low:g}, {high:g}]")
        return Uniform(low, high)
    if kind == "normal":
        mean, std = _pair(spec["normal"], "normal [mean, std]")
        if std < 0.0:
            raise DistributionSpecError(f"normal needs std >= 0, got {std:g}")
        low, high = _pair(spec["clip"], "clip") if "clip" in spec else (-math.inf, math.inf)
        if not low <= high:
            raise DistributionSpecError(f"clip needs low <= high, got [{low:g}, {high:g}]")
        return Normal(mean, std, low, high)
    if kind == "choice":
        options = spec["choice"]
        if not isinstance(options, list) or not options:
            raise DistributionSpecError(f"choice needs a non-empty list of options, got {options!r}")
        if "weights" not in spec:
            return Choice(tuple(options))
        weights = spec["weights"]
        if not (
            isinstance(weights, list)
            and len(weights) == len(options)
            and all(_is_number(w) and w >= 0 for w in weights)
            and sum(weights) > 0
        ):
            raise DistributionSpecError(
                f"weights needs {len(options)} numbers >= 0 (one per option, not all 0), got {weights!r}"
            )
        total = float(sum(weights))
        return Choice(tuple(options), tuple(float(w) / total for w in weights))
    bounds = spec["integer"]
    if not (
        isinstance(bounds, list)
        and len(bounds) == 2
        and all(isinstance(b, int) and not isinstance(b, bool) for b in bounds)
        and bounds[0] <= bounds[1]
    ):
        raise DistributionSpecError(
            f"integer needs [low, high], two integers with low <= high, got {bounds!r}"
        )
    return IntegerRange(bounds[0], bounds[1])
