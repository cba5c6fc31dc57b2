"""Control objectives (Section IV-A..D): load distribution (7), formation, path following (8) and
headings. ENU world frame [m], headings from +x counter-clockwise [rad].
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from nsb_transport.paths.paths import Path


def validate_load_shares(shares: np.ndarray, n_vehicles: int, sum_tolerance: float = 1e-6) -> np.ndarray:
    """Check rho (n,): finite, every share > 0, sum 1 within ``sum_tolerance``; returns a copy."""
    rho = np.array(shares, dtype=float)
    if rho.shape != (n_vehicles,):
        raise ValueError(f"load shares rho: expected shape ({n_vehicles},), got {rho.shape}")
    if not np.all(np.isfinite(rho)) or np.any(rho <= 0.0):
        raise ValueError(f"load shares rho: every share must be finite and > 0, got {rho}")
    if abs(rho.sum() - 1.0) > sum_tolerance:
        raise ValueError(f"load shares rho: must sum to 1, got sum {rho.sum():.9g} for {rho}")
    return rho


class LoadShares:
    """Desired load shares rho_i of (7), constant or time-varying.

    ``shares``: a sequence of n floats, or a callable t [s] -> (n,) for shares that change in time
    (on-board energy, ...). Every value is validated (positive, summing to 1) with ``ValueError``.
    """

    def __init__(
        self, shares: np.ndarray | Callable[[float], np.ndarray], n_vehicles: int, sum_tolerance: float = 1e-6
    ) -> None:
        self.n_vehicles = n_vehicles
        self.sum_tolerance = sum_tolerance
        if callable(shares):
            self._shares_of_time = shares
            self._constant = None
            validate_load_shares(shares(0.0), n_vehicles, sum_tolerance)
        else:
            self._constant = validate_load_shares(shares, n_vehicles, sum_tolerance)

    @classmethod
    def even(cls, n_vehicles: int) -> LoadShares:
        """rho_i = 1/n (the paper's scenario)."""
        return cls(np.full(n_vehicles, 1.0 / n_vehicles), n_vehicles)

    def at(self, t_s: float) -> np.ndarray:
        """Validated rho (n,) at time t [s]."""
        if self._constant is not None:
            return self._constant  # validated once
        return validate_load_shares(self._shares_of_time(t_s), self.n_vehicles, self.sum_tolerance)


class MovingAverage:
    """Moving average over the last ``window`` samples of n channels (the low-pass filter of
    Section IV-A for the cable force norms); averages what it has until the window is full."""

    def __init__(self, n_channels: int, window: int) -> None:
        if window < 1:
            raise ValueError(f"MovingAverage: window must be >= 1 sample, got {window}")
        self._buffer = np.zeros((window, n_channels))
        self._count = 0
        self._index = 0
        self._sum = np.zeros(n_channels)

    def update(self, sample: np.ndarray) -> np.ndarray:
        """Add one sample (n,) and return the filtered value (n,) (same unit)."""
        sample = np.asarray(sample, dtype=float)
        self._sum += sample - self._buffer[self._index]
        self._buffer[self._index] = sample
        self._index = (self._index + 1) % len(self._buffer)
        self._count = min(self._count + 1, len(self._buffer))
        if self._index == 0:
            # Re-sum once per wrap so round-off of the running sum does not accumulate.
            self._sum = self._buffer.sum(axis=0)
        return self._sum / self._count


def desired_relative_altitudes(
    relative_z_m: np.ndarray,
    filtered_force_n: np.ndarray,
    load_shares: np.ndarray,
    altitude_gain_m: float,
    force_gain_1_n: float | np.ndarray,
) -> np.ndarray:
    """xi*_r,i,z (n,) [m] of (7): xi_r,i,z - k_w1 tanh(k_w2 (f_i / rho_i - sum_j f_j)).

    ``relative_z_m`` (n,) [m], ``filtered_force_n`` (n,) [N], ``load_shares`` rho (n,),
    ``altitude_gain_m`` k_w1 [m], ``force_gain_1_n`` k_w2 [1/N], one or per vehicle (n,)
    (``share_force_gains``). A vehicle carrying more than its share (f_i / rho_i > sum f) is sent
    lower.
    """
    f = np.asarray(filtered_force_n, dtype=float)
    excess_n = f / load_shares - f.sum()
    return np.asarray(relative_z_m, dtype=float) - altitude_gain_m * np.tanh(force_gain_1_n * excess_n)


def share_force_gains(
    load_shares: np.ndarray,
    load_law: str,
    force_gain_1_n: float,
    share_loop_gain_1_s: float,
    altitude_gain_m: float,
    formation_gain_1_s: float,
    load_stiffness_n_m: np.ndarray,
) -> np.ndarray:
    """k_w,2 of (7) per vehicle (n,) [1/N] (``ControllerParams.load_law``).

    "paper": ``force_gain_1_n`` for all. "scheduled": a rho_i / (K_r1 K_r2 k_w1 S_i), with a
    ``share_loop_gain_1_s`` [1/s], K_r1 K_r2 ``formation_gain_1_s`` [1/s], k_w1
    ``altitude_gain_m`` [m] and S_i ``load_stiffness_n_m`` (n,) [N/m]: the small-signal altitude
    rate becomes a (f_i - rho_i sum f) / S_i, a loop gain of a wherever the cable acts with S_i
    (the payload held, near its modes), whatever rho_i and S_i.
    """
    rho = np.asarray(load_shares, dtype=float)
    if load_law == "paper":
        return np.full(rho.shape, force_gain_1_n)
    return share_loop_gain_1_s * rho / (formation_gain_1_s * altitude_gain_m * np.asarray(load_stiffness_n_m))


def tilt_slope(
    filtered_force_n: np.ndarray, load_shares: np.ndarray, offsets_m: np.ndarray, depth_m: float
) -> np.ndarray:
    """The formation tilt s (2,) [-] the share errors ask for (``share_tilt_gain_1_s``):
    sum_j (f_j - rho_j F) r_j / (F h), ``filtered_force_n`` f (n,) [N], rho ``load_shares`` (n,),
    r ``offsets_m`` (n, 2) [m] about the formation centre, h ``depth_m`` the payload's depth
    below the vehicles' mean [m]. Tilting the formation by s (vehicle i raised by r_i . s) moves
    the payload until the cables balance again and shifts rho_i F h r_i^T M^-1 s onto vehicle i,
    M = sum_j rho_j r_j r_j^T; this is the rho-weighted least-squares inverse of that (on a line,
    the part of s along it). Zeros without load (F = 0)."""
    f = np.asarray(filtered_force_n, dtype=float)
    total_n = float(f.sum())
    if total_n <= 0.0:
        return np.zeros(2)
    excess_n = f - np.asarray(load_shares, dtype=float) * total_n
    return np.asarray(excess_n @ np.asarray(offsets_m, dtype=float) / (total_n * depth_m))


def tilt_gain_top_up(
    gain_1_s: float,
    force_gains_1_n: np.ndarray,
    load_shares: np.ndarray,
    offsets_m: np.ndarray,
    total_force_n: float,
    depth_m: float,
    formation_gain_1_s: float,
    altitude_gain_m: float,
) -> float:
    """b of the tilt term [1/s]: ``gain_1_s`` less (7)'s own low-frequency gain on the tilt, at
    least 0 (``share_tilt_gain_1_s``). Through the tilt's stiffness S_tilt,i = rho_i F h / m
    (m the largest eigenvalue of M = sum_j rho_j r_j r_j^T [m^2]), (7)'s term
    K_r1 K_r2 k_w1 tanh(k_w2,i (f_i / rho_i - F)) has the small-signal gain
    K_r1 K_r2 k_w1 k_w2,i F h / m; its mean over the fleet is subtracted. ``force_gains_1_n``
    k_w2 (n,) [1/N], F ``total_force_n`` [N], h ``depth_m`` [m], K_r1 K_r2
    ``formation_gain_1_s`` [1/s], k_w1 ``altitude_gain_m`` [m]."""
    r = np.asarray(offsets_m, dtype=float)
    moment = (np.asarray(load_shares, dtype=float)[:, None] * r).T @ r
    widest_m2 = float(np.linalg.eigvalsh(moment)[-1])
    own = formation_gain_1_s * altitude_gain_m * float(np.mean(force_gains_1_n)) * total_force_n * depth_m
    return max(0.0, gain_1_s - own / widest_m2)


def tilt_altitude_rates(
    offsets_m: np.ndarray, slope: np.ndarray, gain_1_s: float, rate_bound_m_s: float
) -> np.ndarray:
    """Relative altitude rates (n,) [m/s] of the tilt term of (7): K tanh(-b r_i . s / K), b
    ``gain_1_s`` [1/s], K ``rate_bound_m_s`` (K_r,1 of (14)) [m/s], r ``offsets_m`` (n, 2) [m],
    s ``slope`` (2,) [-] (low-passed ``tilt_slope``): a vehicle on the side carrying too much sinks."""
    lean_m = np.asarray(offsets_m, dtype=float) @ np.asarray(slope, dtype=float)
    return rate_bound_m_s * np.tanh(-gain_1_s * lean_m / rate_bound_m_s)


class Formation:
    """Desired relative x-y positions xi*_r,i,xy (Section IV-B), ENU world axes [m].

    ``offsets``: (n, 2) [m] constant offsets, or a callable t [s] -> (n, 2) for a time-varying
    formation. ``offset_rates``: optional callable t -> (n, 2) [m/s]; for a time-varying formation
    without it, rates are central differences with step ``rate_step_s`` [s]. Offsets must have zero
    mean: they are positions relative to the mean vehicle position.
    """

    def __init__(
        self,
        offsets: np.ndarray | Callable[[float], np.ndarray],
        offset_rates: Callable[[float], np.ndarray] | None = None,
        rate_step_s: float = 1e-3,
        mean_tolerance_m: float = 1e-6,
    ) -> None:
        self.mean_tolerance_m = mean_tolerance_m
        if callable(offsets):
            self.constant = False
            self._offsets = offsets
            self._rates = offset_rates
            self._rate_step_s = rate_step_s
            self.n_vehicles = self.offsets_m(0.0).shape[0]
        else:
            constant = self._checked(np.asarray(offsets, dtype=float))
            self._constant_offsets = constant
            self._offsets = lambda _t: constant
            self._rates = lambda _t: np.zeros_like(constant)
            self.n_vehicles = constant.shape[0]
            self.constant = True

    @classmethod
    def regular_polygon(
        cls, n_vehicles: int, side_length_m: float, orientation_rad: float = 0.0
    ) -> Formation:
        """Regular n-gon of edge ``side_length_m`` [m] centred on the mean; vertex 0 at angle
        ``orientation_rad`` [rad] from +x (n = 2: two vehicles ``side_length_m`` apart). The
        paper's 4 m square is ``regular_polygon(4, 4.0, pi/4)`` (edges along x and y)."""
        if n_vehicles < 2:
            raise ValueError(f"Formation.regular_polygon: n_vehicles must be >= 2, got {n_vehicles}")
        if side_length_m <= 0.0:
            raise ValueError(f"Formation.regular_polygon: side_length_m must be > 0, got {side_length_m}")
        circumradius = side_length_m / (2.0 * math.sin(math.pi / n_vehicles))
        angles = orientation_rad + 2.0 * math.pi * np.arange(n_vehicles) / n_vehicles
        return cls(circumradius * np.column_stack((np.cos(angles), np.sin(angles))))

    def _checked(self, offsets: np.ndarray) -> np.ndarray:
        if offsets.ndim != 2 or offsets.shape[1] != 2:
            raise ValueError(f"Formation: offsets must have shape (n, 2), got {offsets.shape}")
        mean = offsets.mean(axis=0)
        if np.any(np.abs(mean) > self.mean_tolerance_m):
            raise ValueError(
                f"Formation: offsets must have zero mean (relative to the centroid), mean {mean}"
            )
        return offsets

    def offsets_m(self, t_s: float) -> np.ndarray:
        """xi*_r,xy (n, 2) [m] at time t [s]."""
        if self.constant:
            return self._constant_offsets  # checked once
        return self._checked(np.asarray(self._offsets(t_s), dtype=float))

    def rates_m_s(self, t_s: float) -> np.ndarray:
        """d xi*_r,xy / dt (n, 2) [m/s] at time t [s]."""
        if self._rates is not None:
            return np.asarray(self._rates(t_s), dtype=float)
        h = self._rate_step_s
        return (np.asarray(self._offsets(t_s + h)) - np.asarray(self._offsets(t_s - h))) / (2.0 * h)


def desired_speed(speed_max_m_s: float, gain_1: float, gain_2_1_m: float, path_error_m: float) -> float:
    """nu* [m/s] of (8): nu*_max / (1 + k_l1 tanh(k_l2 ||xi_l - xi*(s)||)); k_l2 in [1/m]."""
    return speed_max_m_s / (1.0 + gain_1 * math.tanh(gain_2_1_m * path_error_m))


class SwingLowPass:
    """First-order low-pass of h_xy = (mean vehicle position - payload position)_xy [m] with
    time constant ``washout_s`` [s], started at the first value
    (``ControllerParams.swing_damping_gain_1_s``); ``update`` returns h_xy less it (2,)."""

    def __init__(self, washout_s: float) -> None:
        self.washout_s = washout_s
        self._low: np.ndarray | None = None
        self._t_s = 0.0

    def update(self, t_s: float, h_xy_m: np.ndarray) -> np.ndarray:
        h = np.asarray(h_xy_m, dtype=float)
        if self._low is None:
            self._low = h.copy()
        else:
            self._low = self._low + (1.0 - math.exp(-(t_s - self._t_s) / self.washout_s)) * (h - self._low)
        self._t_s = t_s
        return h - self._low


class RateLowPass:
    """``stages`` first-order low-pass stages in series, each with time constant
    ``time_constant_s`` [s] (0: values pass unchanged), started at the first value
    (``ControllerParams.swing_rate_filter_s``)."""

    def __init__(self, time_constant_s: float, stages: int) -> None:
        self.time_constant_s = time_constant_s
        self._stages: list[np.ndarray] = []
        self._count = stages
        self._t_s = 0.0

    def update(self, t_s: float, value: np.ndarray) -> np.ndarray:
        x = np.asarray(value, dtype=float)
        if self.time_constant_s <= 0.0:
            return x
        if not self._stages:
            self._stages = [x.copy() for _ in range(self._count)]
        else:
            step = 1.0 - math.exp(-(t_s - self._t_s) / self.time_constant_s)
            for j in range(self._count):
                self._stages[j] = self._stages[j] + step * (x - self._stages[j])
                x = self._stages[j]
        self._t_s = t_s
        return self._stages[-1].copy()


class PathIntegral:
    """The integral term of the payload demand (``ControllerParams.path_integral_gain_1_s2``), in
    the path's frame so that a steady turn is a steady error: K_i times the time integrals of the
    path error e = xi*_new - xi_l [m] across the path (horizontal, normal to the heading psi*)
    and vertical, each integrand tanh(K_l,2 e) / K_l,2 (saturated as the proportional term of
    (14) is; K_l,2 of x across, of z vertical), clamped so that the term stays within
    ``limit_m_s``, and held while ``hold`` (the avoidance acts). Starts at 0."""

    def __init__(self, gain_1_s2: float, limit_m_s: float, error_gain_1_m: np.ndarray) -> None:
        self.gain_1_s2 = gain_1_s2
        gains = np.asarray(error_gain_1_m, dtype=float)
        self._scale = np.array([gains[0], gains[2]])
        self._bound = limit_m_s / gain_1_s2 if gain_1_s2 > 0.0 else 0.0
        self._integral = np.zeros(2)
        self._t_s: float | None = None

    def update(self, t_s: float, error_m: np.ndarray, heading_rad: float, hold: bool) -> np.ndarray:
        """The term (3,) [m/s, ENU] at ``t_s`` [s] for the path error ``error_m`` (3,) [m] on a
        path heading ``heading_rad`` [rad]."""
        since_s = 0.0 if self._t_s is None else t_s - self._t_s
        self._t_s = t_s
        error = np.asarray(error_m, dtype=float)
        across = np.array([-math.sin(heading_rad), math.cos(heading_rad)])
        if not hold:
            errors = np.array([across @ error[:2], error[2]])
            self._integral = self._integral + since_s * np.tanh(self._scale * errors) / self._scale
        self._integral = np.clip(self._integral, -self._bound, self._bound)
        correction = self.gain_1_s2 * self._integral
        return np.array([correction[0] * across[0], correction[0] * across[1], correction[1]])


def turn_sample_distances(lookahead_m: float, samples: int) -> np.ndarray:
    """d_j (samples,) [m]: where the turn limit looks, from 0 to ``lookahead_m`` ahead."""
    return np.linspace(0.0, lookahead_m, samples)


END_OF_PATH_TOLERANCE_M = 0.5
"""A run on an open path has reached its end when s(t) is this close to the path's length and
the payload this close to the path [m] (``engine.reached_path_end``); nu* slows to zero over
the path's last metres (``end_slowdown_factor``), so s approaches the end asymptotically."""


def end_slowdown_factor(remaining_m: float, distance_m: float, smooth: bool) -> float:
    """Factor of nu* before an open path's end (``ControllerParams.end_slowdown_profile``):
    x (2 - x) if ``smooth`` else x, x = ``remaining_m`` / ``distance_m`` clipped to [0, 1]."""
    x = min(1.0, max(0.0, remaining_m / distance_m))
    return x * (2.0 - x) if smooth else x


def path_arcs(s_m: float, ds_m: float, lookahead_m: float, samples: int) -> np.ndarray:
    """Arc lengths (3 + 2 samples,) [m] an update evaluates: s, s -+ ds, then s + d_j -+ ds."""
    ahead = s_m + turn_sample_distances(lookahead_m, samples)
    pairs = np.column_stack((ahead - ds_m, ahead + ds_m)).ravel()
    return np.concatenate(([s_m, s_m - ds_m, s_m + ds_m], pairs))


def turn_speed_limit(
    tangent_pairs: np.ndarray, span_m: float, distances_m: np.ndarray, accel_m_s2: float
) -> float:
    """Cap on nu* [m/s] (``ControllerParams.turn_acceleration_max_m_s2``): min over j of
    sqrt(a (1 / kappa_j + 2 d_j)), kappa_j the curvature [1/m] of the path's horizontal
    projection at d_j ahead, from unit tangents (2 J, 3) taken ``span_m`` apart around it (the
    heading change over the span, times the tangents' level part cos theta: the horizontal
    turn rate per metre of path). inf when off (a = 0) or where the path is straight."""
    if accel_m_s2 <= 0.0:
        return math.inf
    before, after = tangent_pairs[0::2], tangent_pairs[1::2]
    turn = np.abs(wrap_angles(np.arctan2(after[:, 1], after[:, 0]) - np.arctan2(before[:, 1], before[:, 0])))
    level = 0.5 * (np.hypot(before[:, 0], before[:, 1]) + np.hypot(after[:, 0], after[:, 1]))
    curvature = level * turn / span_m
    bends = curvature > 0.0
    if not bends.any():
        return math.inf
    braking_m = 2.0 * np.asarray(distances_m)[bends]
    return float(np.min(np.sqrt(accel_m_s2 * (1.0 / curvature[bends] + braking_m))))


def traversal_time_s(
    path: Path,
    speed_max_m_s: float,
    turn_acceleration_max_m_s2: float,
    end_slowdown_distance_m: float = 0.0,
    end_slowdown_smooth: bool = True,
) -> float:
    """Time [s] to fly ``path`` (a ``Path``) at nu*_max [m/s] slowed in its turns to
    sqrt(a / kappa) (``ControllerParams.turn_acceleration_max_m_s2``; 0: no slow-down), kappa the
    horizontal curvature on a 0.25 m grid, and on an open path slowed before its end
    (``end_slowdown_factor`` over ``end_slowdown_distance_m``; 0: not) up to
    END_OF_PATH_TOLERANCE_M from it, where a run stops: the integral of ds / nu*(s). Braking
    before the turns and the path error's slow-down of (8) are left to the margins of the run's
    time bound."""
    length_m = float(path.length_m)
    slows_at_end = end_slowdown_distance_m > 0.0 and not bool(path.closed)
    if length_m <= 0.0 or (turn_acceleration_max_m_s2 <= 0.0 and not slows_at_end):
        return length_m / speed_max_m_s
    end_m = length_m - END_OF_PATH_TOLERANCE_M if slows_at_end else length_m
    if end_m <= 0.0:
        return 0.0
    arcs = np.linspace(0.0, end_m, max(3, int(end_m / 0.25) + 1))
    speed = np.full(arcs.shape, speed_max_m_s)
    if turn_acceleration_max_m_s2 > 0.0:
        _, tangents = path.position_and_tangent(arcs)
        heading = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))
        curvature = np.abs(np.gradient(heading, arcs)) * np.hypot(tangents[:, 0], tangents[:, 1])
        with np.errstate(divide="ignore"):
            speed = np.minimum(speed, np.sqrt(turn_acceleration_max_m_s2 / curvature))
    if slows_at_end:
        factor = [
            end_slowdown_factor(length_m - s, end_slowdown_distance_m, end_slowdown_smooth) for s in arcs
        ]
        speed = speed * np.asarray(factor)
    pace = 1.0 / speed
    return float(np.sum(0.5 * (pace[1:] + pace[:-1]) * np.diff(arcs)))


def path_angles(tangent: np.ndarray) -> tuple[float, float]:
    """(psi*, theta*) [rad] of Section IV-C from the unit tangent d xi*/ds (3,)."""
    # Paper-notes: "d xi*/d y*" etc. in the definitions of psi*, theta* mean dy*/ds, dx*/ds, dz*/ds.
    psi = math.atan2(tangent[1], tangent[0])
    theta = math.atan2(tangent[2], math.hypot(tangent[0], tangent[1]))
    return psi, theta


def path_velocity(speed_m_s: float, heading_rad: float, climb_rad: float) -> np.ndarray:
    """v* (3,) [m/s] of (14) for nu*, psi*, theta*."""
    # Paper-notes (14): printed [nu s(theta), nu c(theta) c(psi), nu c(theta) s(psi)] is permuted;
    # the tangent direction is [c(theta) c(psi), c(theta) s(psi), s(theta)].
    c = math.cos(climb_rad)
    return speed_m_s * np.array([c * math.cos(heading_rad), c * math.sin(heading_rad), math.sin(climb_rad)])


def heading_errors(desired_rad: float, yaw_rad: np.ndarray) -> np.ndarray:
    """psi* - psi_i (n,) [rad], wrapped to (-pi, pi]."""
    return wrap_angles(desired_rad - np.asarray(yaw_rad, dtype=float))


def wrap_angles(angle_rad: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to (-pi, pi], element-wise (vector form of ``frames.wrap_angle``)."""
    return math.pi - np.mod(math.pi - np.asarray(angle_rad, dtype=float), 2.0 * math.pi)
