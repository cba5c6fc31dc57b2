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

    ``window_m``: arc length searched on each side of the previous s per update [m].
    ``step_m``: coarse sampling step of the search [m], refined twice by 10 about the best sample.
    ``initial_s_m``: first s [m]; ``None`` runs one global search over the whole path at the first
    update. On closed paths s is unwrapped (continuous, may exceed the length).
    """

    def __init__(
        self,
        path: Path,
        window_m: float = 5.0,
        step_m: float = 0.25,
        initial_s_m: float | None = None,
    ) -> None:
        if window_m <= 0.0:
            raise ValueError(f"ClosestPointTracker: window_m must be > 0, got {window_m}")
        if not 0.0 < step_m <= window_m:
            raise ValueError(f"ClosestPointTracker: step_m must be in (0, window_m], got {step_m}")
        self.path = path
        self.window_m = float(window_m)
        self.step_m = float(step_m)
        self._s_m = None if initial_s_m is None else float(initial_s_m)

    @property
    def s_m(self) -> float | None:
        """Current arc length [m] (``None`` before the first update without an initial value)."""
        return self._s_m

    def update(self, point_m: np.ndarray) -> float:
        """Advance s to the closest point of ``point_m`` (3,) [m] within the window; returns s [m]."""
        point = np.asarray(point_m, dtype=float).reshape(3)
        if self._s_m is None:
            low, high = 0.0, self.path.length_m
        else:
            low, high = self._s_m - self.window_m, self._s_m + self.window_m
        if not self.path.closed:
            low, high = max(low, 0.0), min(high, self.path.length_m)
        count = max(3, int(np.ceil((high - low) / self.step_m)) + 1)
        samples = np.linspace(low, high, count)
        distance_sq = np.sum((self.path.position(samples) - point) ** 2, axis=1)
        k = int(np.argmin(distance_sq))
        s = float(samples[k])
        if 0 < k < count - 1:
            # Vertex of the parabola through the best sample and its neighbours.
            below, mid, above = distance_sq[k - 1], distance_sq[k], distance_sq[k + 1]
            curvature = below - 2.0 * mid + above
            if curvature > 0.0:
                s += 0.5 * (samples[1] - samples[0]) * (below - above) / curvature
        # One projection step onto the tangent polishes the vertex (exact on straight parts).
        position, tangent = self.path.position_and_tangent(s)
        s = min(high, max(low, s + float(tangent @ (point - position))))
        self._s_m = s
        return s
