"""Closest-point parameter s(t) = argmin_s ||xi_l(t) - xi*(s)|| (Section IV-C), tracked locally.

A global argmin jumps between branches where a path passes near itself (the figure-eight over
the origin). The tracker only searches a window of arc length around its previous value, so s(t)
moves by at most ``window_m`` per update and follows the branch it is on.
"""

from __future__ import annotations

import numpy as np

from nsb_transport.paths.paths import Path


class ClosestPointTracker:
    """Tracks s [m] along ``path`` for a moving point (ENU [m]).

    ``window_m``: s moves by at most this per update [m] (it follows the branch it is on).
    ``step_m``: sampling step [m] of the global search of the first update, and of the windowed
    search that takes over if the local iteration does not settle.
    ``initial_s_m``: first s [m]; ``None`` runs one global search over the whole path at the first
    update. On closed paths s is unwrapped (continuous, may exceed the length).
    ``iterations``: projection steps s <- s + t(s) . (p - xi*(s)) per update; each contracts the
    error by ~ kappa d (curvature times distance to the path), so a few reach the closest point.
    ``tolerance_m``: the iteration has settled when its step is below this [m].
    """

    def __init__(
        self,
        path: Path,
        window_m: float = 5.0,
        step_m: float = 0.25,
        initial_s_m: float | None = None,
        iterations: int = 5,
        tolerance_m: float = 1e-4,
    ) -> None:
        if window_m <= 0.0:
            raise ValueError(f"ClosestPointTracker: window_m must be > 0, got {window_m}")
        if not 0.0 < step_m <= window_m:
            raise ValueError(f"ClosestPointTracker: step_m must be in (0, window_m], got {step_m}")
        if iterations < 1:
            raise ValueError(f"ClosestPointTracker: iterations must be >= 1, got {iterations}")
        self.path = path
        self.window_m = float(window_m)
        self.step_m = float(step_m)
        self.iterations = int(iterations)
        self.tolerance_m = float(tolerance_m)
        self._s_m = None if initial_s_m is None else float(initial_s_m)

    @property
    def s_m(self) -> float | None:
        """Current arc length [m] (``None`` before the first update without an initial value)."""
        return self._s_m

    def _bounds(self, low: float, high: float) -> tuple[float, float]:
        if not self.path.closed:
            return max(low, 0.0), min(high, self.path.length_m)
        return low, high

    def _sampled(self, point: np.ndarray, low: float, high: float) -> float:
        """Closest of samples every step_m in [low, high], refined on the parabola through it
        and its neighbours."""
        count = max(3, int(np.ceil((high - low) / self.step_m)) + 1)
        samples = np.linspace(low, high, count)
        distance_sq = np.sum((self.path.position(samples) - point) ** 2, axis=1)
        k = int(np.argmin(distance_sq))
        s = float(samples[k])
        if 0 < k < count - 1:
            below, mid, above = distance_sq[k - 1], distance_sq[k], distance_sq[k + 1]
            curvature = below - 2.0 * mid + above
            if curvature > 0.0:
                s += 0.5 * (samples[1] - samples[0]) * (below - above) / curvature
        return s

    def _projected(self, point: np.ndarray, s: float, low: float, high: float) -> tuple[float, bool]:
        """Projection iterations from s, kept in [low, high]; (s, settled)."""
        for _ in range(self.iterations):
            position, tangent = self.path.position_and_tangent(s)
            step = float(tangent @ (point - position))
            s = min(high, max(low, s + step))
            if abs(step) < self.tolerance_m:
                return s, True
        return s, False

    def update(self, point_m: np.ndarray) -> float:
        """Advance s to the closest point of ``point_m`` (3,) [m] within the window; returns s [m]."""
        point = np.asarray(point_m, dtype=float).reshape(3)
        if self._s_m is None:
            low, high = self._bounds(0.0, self.path.length_m)
            s, _ = self._projected(point, self._sampled(point, low, high), low, high)
        else:
            low, high = self._bounds(self._s_m - self.window_m, self._s_m + self.window_m)
            s, settled = self._projected(point, self._s_m, low, high)
            if not settled:
                s, _ = self._projected(point, self._sampled(point, low, high), low, high)
        self._s_m = s
        return s
