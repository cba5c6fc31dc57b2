"""Reference paths parameterised by arc length s [m] (Section IV-C), in the ENU world frame [m].

Every path offers ``position(s)``, ``tangent(s)`` (unit vector d xi*/ds), ``length_m`` and
``closed``. Positions and tangents accept a float (-> (3,)) or an array (k,) (-> (k, 3)); s is
wrapped onto [0, L) for closed paths and clipped onto [0, L] for open ones.

Line, circle and helix are arc-length parameterised in closed form. The paper's figure-eight
(Section VII) and the smooth curve through waypoints are reparameterised numerically: the arc
length S(t) of their native parameter t is tabulated (Gauss-Legendre per interval) and t(s)
interpolated, which keeps |d xi*/ds| = 1 to about 1e-6 with the default table.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.interpolate import CubicSpline

from nsb_transport.paths import arc_table_kernel

ArrayOrFloat = float | np.ndarray

# Array form of a path for numba kernels (``control.controller_kernel``): ``PathArrays.values``
# holds [length [m], closed (0/1), then per kind: line start (3) [m], direction (3); helix centre
# (3) [m], radius [m], start angle [rad], angle per arc length [rad/m], climb per arc length [-];
# table grid step h [m] with the positions and unit tangents in ``grid_pos``, ``grid_tan``].
PATH_LINE, PATH_HELIX, PATH_TABLE = 0, 1, 2
PV_LENGTH, PV_CLOSED, PV_DATA = 0, 1, 2


class PathArrays(NamedTuple):
    """A path as arrays: ``kind`` (PATH_*), ``values`` (see above), ``grid_pos`` and
    ``grid_tan`` (k, 3) (the arc table; (2, 3) zeros for the closed-form kinds)."""

    kind: int
    values: np.ndarray
    grid_pos: np.ndarray
    grid_tan: np.ndarray


def _path_arrays(kind: int, length_m: float, closed: bool, *data: float) -> PathArrays:
    values = np.array([length_m, 1.0 if closed else 0.0, *data])
    return PathArrays(kind, values, np.zeros((2, 3)), np.zeros((2, 3)))


class Path(ABC):
    """A curve xi*(s) in ENU [m] parameterised by its arc length s [m]."""

    length_m: float
    closed: bool

    def _arc(self, s_m: ArrayOrFloat) -> np.ndarray:
        s = np.asarray(s_m, dtype=float)
        if self.closed:
            return np.mod(s, self.length_m)
        return np.clip(s, 0.0, self.length_m)

    def position(self, s_m: ArrayOrFloat) -> np.ndarray:
        """Point xi*(s) [m], (3,) for a scalar s or (k, 3) for s of shape (k,)."""
        return self._position(self._arc(s_m))

    def tangent(self, s_m: ArrayOrFloat) -> np.ndarray:
        """Unit tangent d xi*/ds (dimensionless), (3,) or (k, 3) like ``position``."""
        return self._tangent(self._arc(s_m))

    def position_and_tangent(self, s_m: ArrayOrFloat) -> tuple[np.ndarray, np.ndarray]:
        """``(position(s), tangent(s))`` [m], [-], in one call."""
        return self.position(s_m), self.tangent(s_m)

    def arrays(self) -> PathArrays | None:
        """The path as arrays for numba kernels, or None for a kind they do not know."""
        return None

    def wrap_delta(self, delta_s_m: float) -> float:
        """An arc-length difference [m] mapped to [-L/2, L/2) on closed paths, unchanged on open."""
        if not self.closed:
            return delta_s_m
        half = 0.5 * self.length_m
        return float(np.mod(delta_s_m + half, self.length_m) - half)

    @abstractmethod
    def _position(self, s: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _tangent(self, s: np.ndarray) -> np.ndarray: ...


def _stack(*components: np.ndarray) -> np.ndarray:
    """Stack broadcast components along the last axis: scalars -> (3,), (k,) -> (k, 3)."""
    return np.stack(np.broadcast_arrays(*components), axis=-1)


class LinePath(Path):
    """Straight segment from ``start_m`` to ``end_m`` (both (3,) ENU [m])."""

    def __init__(self, start_m: np.ndarray, end_m: np.ndarray) -> None:
        self.start_m = np.asarray(start_m, dtype=float).reshape(3)
        end = np.asarray(end_m, dtype=float).reshape(3)
        self.length_m = float(np.linalg.norm(end - self.start_m))
        if self.length_m <= 0.0:
            raise ValueError("LinePath: start_m and end_m must differ")
        self.closed = False
        self._direction = (end - self.start_m) / self.length_m

    def arrays(self) -> PathArrays:
        return _path_arrays(PATH_LINE, self.length_m, self.closed, *self.start_m, *self._direction)

    def _position(self, s: np.ndarray) -> np.ndarray:
        return self.start_m + s[..., None] * self._direction

    def _tangent(self, s: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self._direction, s.shape + (3,)).copy()


class HelixPath(Path):
    """Helix about a vertical axis through ``center_m`` (3,) [m]: radius ``radius_m``, climbing
    ``climb_per_turn_m`` per turn (0 gives a horizontal circle), counter-clockwise seen from
    above, starting at angle ``start_angle_rad`` from +x, for ``turns`` turns (``None``: a closed
    circle, only when the climb is 0)."""

    def __init__(
        self,
        center_m: np.ndarray,
        radius_m: float,
        climb_per_turn_m: float = 0.0,
        turns: float | None = 1.0,
        start_angle_rad: float = 0.0,
    ) -> None:
        if radius_m <= 0.0:
            raise ValueError(f"HelixPath: radius_m must be > 0, got {radius_m}")
        if turns is None and climb_per_turn_m != 0.0:
            raise ValueError("HelixPath: turns=None (closed) needs climb_per_turn_m = 0")
        if turns is not None and turns <= 0.0:
            raise ValueError(f"HelixPath: turns must be > 0, got {turns}")
        self.center_m = np.asarray(center_m, dtype=float).reshape(3)
        self.radius_m = float(radius_m)
        self.start_angle_rad = float(start_angle_rad)
        self._turn_length_m = math.hypot(2.0 * math.pi * radius_m, climb_per_turn_m)
        self._climb_per_m = climb_per_turn_m / self._turn_length_m
        self._angle_per_m = 2.0 * math.pi / self._turn_length_m
        self.closed = turns is None
        self.length_m = self._turn_length_m * (1.0 if turns is None else float(turns))

    def arrays(self) -> PathArrays:
        return _path_arrays(
            PATH_HELIX,
            self.length_m,
            self.closed,
            *self.center_m,
            self.radius_m,
            self.start_angle_rad,
            self._angle_per_m,
            self._climb_per_m,
        )

    def _position(self, s: np.ndarray) -> np.ndarray:
        a = self.start_angle_rad + self._angle_per_m * s
        c = self.center_m
        return _stack(
            c[0] + self.radius_m * np.cos(a),
            c[1] + self.radius_m * np.sin(a),
            c[2] + self._climb_per_m * s,
        )

    def _tangent(self, s: np.ndarray) -> np.ndarray:
        a = self.start_angle_rad + self._angle_per_m * s
        horizontal = self.radius_m * self._angle_per_m
        return _stack(-horizontal * np.sin(a), horizontal * np.cos(a), self._climb_per_m + 0.0 * a)


def circle_path(center_m: np.ndarray, radius_m: float, start_angle_rad: float = 0.0) -> HelixPath:
    """Closed horizontal circle at the height of ``center_m`` (3,) [m], counter-clockwise."""
    return HelixPath(center_m, radius_m, 0.0, None, start_angle_rad)


class ReparameterisedPath(Path):
    """A curve c(t), t in [t0, t1], given with its derivative dc/dt, reparameterised by arc length.

    ``curve(t)`` and ``curve_rate(t)`` take t of shape (k,) and return (k, 3) [m] and [m per unit
    t]; |dc/dt| must stay > 0. ``table_intervals`` sets the resolution of the S(t) table and
    ``table_step_m`` [m] the arc-length grid that position and tangent are interpolated on.
    """

    _GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(5)

    def __init__(
        self,
        curve: Callable[[np.ndarray], np.ndarray],
        curve_rate: Callable[[np.ndarray], np.ndarray],
        t0: float,
        t1: float,
        closed: bool = False,
        table_intervals: int = 8192,
        table_step_m: float = 0.05,
    ) -> None:
        if not t1 > t0:
            raise ValueError(f"ReparameterisedPath: need t1 > t0, got [{t0}, {t1}]")
        self._curve = curve
        self._curve_rate = curve_rate
        t_knots = np.linspace(t0, t1, table_intervals + 1)
        half = 0.5 * np.diff(t_knots)
        mid = 0.5 * (t_knots[1:] + t_knots[:-1])
        nodes = (mid[:, None] + half[:, None] * self._GAUSS_NODES[None, :]).ravel()
        speed = np.linalg.norm(curve_rate(nodes), axis=1).reshape(table_intervals, -1)
        if np.min(speed) <= 0.0:
            raise ValueError("ReparameterisedPath: the curve has a point of zero speed")
        segment = half * (speed @ self._GAUSS_WEIGHTS)
        self._t_knots = t_knots
        self._s_knots = np.concatenate(([0.0], np.cumsum(segment)))
        # Cubic Hermite interpolant of S(t) on each interval from the tabulated arc length and
        # speed (error O(h^4)), in Horner coefficients of u = (t - t_k) / h.
        self._t_step = (t1 - t0) / table_intervals
        slope = np.linalg.norm(curve_rate(t_knots), axis=1) * self._t_step
        s0, s1, m0, m1 = self._s_knots[:-1], self._s_knots[1:], slope[:-1], slope[1:]
        self._hermite = np.stack((s0, m0, 3.0 * (s1 - s0) - 2.0 * m0 - m1, 2.0 * (s0 - s1) + m0 + m1), axis=1)
        self.length_m = float(self._s_knots[-1])
        self.closed = closed
        self._build_arc_table(table_step_m)

    def parameter(self, s_m: ArrayOrFloat) -> np.ndarray:
        """Native curve parameter t at arc length s [m], same shape as s."""
        s = np.atleast_1d(self._arc(s_m))
        t = np.interp(s, self._s_knots, self._t_knots)
        # Two Newton steps on the Hermite S(t) = s: the linear interpolation alone is O(h^2).
        k = np.clip(((t - self._t_knots[0]) / self._t_step).astype(np.int64), 0, len(self._hermite) - 1)
        c0, c1, c2, c3 = self._hermite[k].T
        u = (t - self._t_knots[k]) / self._t_step
        for _ in range(2):
            u = u + (s - (((c3 * u + c2) * u + c1) * u + c0)) / ((3.0 * c3 * u + 2.0 * c2) * u + c1)
        return (self._t_knots[k] + u * self._t_step).reshape(np.shape(s_m))

    def _build_arc_table(self, table_step_m: float) -> None:
        # Positions and unit tangents on a uniform arc-length grid: between grid points xi*(s) is
        # the cubic Hermite interpolant of both (error ~ h^4 kappa^3 / 384, < 1e-10 m for the
        # paper's path at h = 0.05 m), far cheaper per call than inverting S(t).
        intervals = max(2, math.ceil(self.length_m / table_step_m))
        s_grid = np.linspace(0.0, self.length_m, intervals + 1)
        t_grid = self.parameter(s_grid)
        rate = self._curve_rate(t_grid)
        self._grid_h = self.length_m / intervals
        self._grid_pos = self._curve(t_grid)
        self._grid_tan = rate / np.linalg.norm(rate, axis=1, keepdims=True)

    def arrays(self) -> PathArrays:
        values = np.array([self.length_m, 1.0 if self.closed else 0.0, self._grid_h])
        return PathArrays(PATH_TABLE, values, self._grid_pos, self._grid_tan)

    def _hermite_arc(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        flat = np.ascontiguousarray(np.atleast_1d(s), dtype=float).ravel()
        position = np.empty((flat.shape[0], 3))
        tangent = np.empty((flat.shape[0], 3))
        arc_table_kernel.evaluate(self._grid_pos, self._grid_tan, self._grid_h, flat, position, tangent)
        shape = np.shape(s) + (3,)
        return position.reshape(shape), tangent.reshape(shape)

    def position_and_tangent(self, s_m: ArrayOrFloat) -> tuple[np.ndarray, np.ndarray]:
        """``(position(s), tangent(s))`` [m], [-], in one evaluation."""
        return self._hermite_arc(self._arc(s_m))

    def _position(self, s: np.ndarray) -> np.ndarray:
        return self._hermite_arc(s)[0]

    def _tangent(self, s: np.ndarray) -> np.ndarray:
        return self._hermite_arc(s)[1]


def figure_eight_path(radius_m: float = 60.0, base_height_m: float = 8.0) -> ReparameterisedPath:
    """The paper's upward figure-eight (Section VII), xi* = [r cos t, r sin 2t, r t/(2 pi) + 8],
    0 <= t <= 2 pi, r = 60 m: about 569 m long, crossing itself over the origin in x-y at heights
    23 m and 53 m."""
    r = float(radius_m)
    if r <= 0.0:
        raise ValueError(f"figure_eight_path: radius_m must be > 0, got {radius_m}")

    def curve(t: np.ndarray) -> np.ndarray:
        return _stack(r * np.cos(t), r * np.sin(2.0 * t), r * t / (2.0 * math.pi) + base_height_m)

    def curve_rate(t: np.ndarray) -> np.ndarray:
        return _stack(-r * np.sin(t), 2.0 * r * np.cos(2.0 * t), r / (2.0 * math.pi) + 0.0 * t)

    return ReparameterisedPath(curve, curve_rate, 0.0, 2.0 * math.pi)


def waypoint_path(waypoints_m: np.ndarray) -> ReparameterisedPath:
    """Smooth (C2, not-a-knot cubic spline) curve through waypoints (k, 3) ENU [m], k >= 2,
    parameterised by chord length and then reparameterised by arc length."""
    points = np.asarray(waypoints_m, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2:
        raise ValueError(f"waypoint_path: waypoints_m must have shape (k>=2, 3), got {points.shape}")
    chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.min(chords) <= 0.0:
        raise ValueError("waypoint_path: consecutive waypoints must differ")
    knots = np.concatenate(([0.0], np.cumsum(chords)))
    spline = CubicSpline(knots, points, axis=0, bc_type="not-a-knot" if len(points) > 2 else "natural")
    rate = spline.derivative()
    return ReparameterisedPath(spline, rate, 0.0, float(knots[-1]))
