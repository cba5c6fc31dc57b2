"""Numba kernel of one ``NsbController`` update (Sections IV-V, eqs. 7-15), ENU [m, m/s, rad].

The plain form is the controller's ``kernel=False`` path built from ``tasks``, ``objectives``,
``nullspace``, ``avoidance`` and ``paths``; test_controller_kernel checks both give the same
numbers. Constants, controller memory and results are flat arrays with the index constants below.
Paths come in the array form of ``paths.Path.arrays``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.paths import arc_table_kernel
from nsb_transport.paths.paths import PATH_HELIX, PATH_LINE, PV_CLOSED, PV_DATA, PV_LENGTH

# Constants (CONSTANTS_SIZE floats), from ControllerParams and the tracker.
K_SPEED_MAX, K_SPEED_GAIN_1, K_SPEED_GAIN_2 = 0, 1, 2
K_PATH_GAIN, K_PATH_GAIN_2 = 3, 6  # 3 each
K_SWING, K_END_SLOWDOWN, K_HEADING_STEP = 9, 10, 11
K_FORMATION_GAIN, K_FORMATION_GAIN_2, K_ALTITUDE_GAIN, K_DISTANCE_BAND = 12, 13, 14, 15
K_HEADING_GAIN, K_HEADING_GAIN_2 = 16, 17
K_DISTANCE_MIN, K_DISTANCE_GAIN, K_DAMPING, K_COINCIDENT = 18, 19, 20, 21
K_RANGE_MIN, K_RANGE_MAX, K_GAIN_LON, K_GAIN_LAT, K_GAIN_VER = 22, 23, 24, 25, 26
K_OFFSET_GAIN, K_OFFSET_FORCE_GAIN = 27, 30  # 3 each
K_HOLD, K_FLEX, K_REDUCTION_MAX, K_REDUCTION_SCALE = 33, 34, 35, 36
K_TRACKER_WINDOW, K_TRACKER_STEP, K_TRACKER_ITERATIONS, K_TRACKER_TOLERANCE = 37, 38, 39, 40
K_SPEED_LIMIT, K_YAW_RATE_LIMIT, K_TEAMMATE_RADIUS, K_NEAR_WEIGHT = 41, 42, 43, 44
K_TURN_ACCELERATION, K_TURN_LOOKAHEAD, K_SWING_DAMPING, K_SWING_WASHOUT = 45, 46, 47, 48
K_PATH_INTEGRAL, K_PATH_INTEGRAL_LIMIT, K_OFFSET_ACROSS, K_END_SMOOTH = 49, 50, 51, 52
K_SWING_RATE_FILTER, K_TILT_GAIN, K_TILT_FILTER = 53, 54, 55
CONSTANTS_SIZE = 56

# What an update keeps for the next (MEMORY_SIZE floats): the swing damping's low-passed h_x,
# h_y [m] (ControllerParams.swing_damping_gain_1_s), the time of the last update [s], 1.0 once
# started, the path error's integral across the path, horizontal and vertical [m s]
# (ControllerParams.path_integral_gain_1_s2), h-dot after the first and the second stage of its
# low-pass, 3 each [m/s] (ControllerParams.swing_rate_filter_s), the tilt slope s after the first
# and the second stage of its low-pass, x and y each [-] (ControllerParams.share_tilt_gain_1_s).
M_SWING, M_TIME, M_STARTED, M_PATH_INTEGRAL, M_SWING_RATE, M_TILT = 0, 2, 3, 4, 6, 12
MEMORY_SIZE = 16

# Smallest depth of the payload below the vehicles' mean taken by the tilt term of (7) [m]
# (objectives.tilt_slope): a payload lifted level with the fleet (at the start, on the ground) has
# no tilt to read.
TILT_DEPTH_MIN_M = 0.5

# Points of the path the turn limit samples, from s to s + turn_lookahead_m (ControllerParams).
TURN_SAMPLES = 6

# Singular values below this fraction of the largest are rank deficiency, not small gains.
RANK_TOLERANCE = 1e-12

# Held fictitious forces per vehicle (HOLD_SIZE columns): varsigma_i (ENU, 3), varsigma_i without
# F_lon (ENU, 3), F_lon.
HOLD_SIZE = 7

# Results (result_size(n) floats): scalars, then blocks of n or of 3.
R_S, R_PATH_ERROR, R_SPEED, R_HEADING_REF, R_CLIMB_REF = 0, 1, 2, 3, 4
R_PATH_POINT, R_REFERENCE, R_OFFSET = 5, 8, 11  # 3 each
R_VECTORS = 14  # then per-vehicle blocks of n, in the order of the functions below


@njit(cache=True)
def r_formation_error(n: int) -> int:
    return R_VECTORS


@njit(cache=True)
def r_altitude_error(n: int) -> int:
    return R_VECTORS + n


@njit(cache=True)
def r_heading_error(n: int) -> int:
    return R_VECTORS + 2 * n


@njit(cache=True)
def r_filtered_force(n: int) -> int:
    return R_VECTORS + 3 * n


@njit(cache=True)
def r_measured_shares(n: int) -> int:
    return R_VECTORS + 4 * n


@njit(cache=True)
def r_pair_distance(n: int) -> int:
    return R_VECTORS + 5 * n


@njit(cache=True)
def r_distance_error(n: int) -> int:
    return r_pair_distance(n) + n * (n - 1) // 2


@njit(cache=True)
def result_size(n: int) -> int:
    return r_distance_error(n) + n * (n - 1) // 2


# Tracker modes of ``update``.
TRACK = 0  # windowed projection from the previous s, in the kernel (path in array form)
GIVEN = 1  # s, points and tangents of [s, s - ds, s + ds] given by the caller


@njit(cache=True)
def _arc(values: np.ndarray, s: float) -> float:
    """s wrapped onto [0, L) (closed) or clipped onto [0, L] (open), as ``Path._arc``."""
    length = values[PV_LENGTH]
    if values[PV_CLOSED] != 0.0:
        return np.mod(s, length)
    return min(max(s, 0.0), length)


@njit(cache=True)
def path_points(
    kind: int,
    values: np.ndarray,
    grid_pos: np.ndarray,
    grid_tan: np.ndarray,
    s_m: np.ndarray,
    pos_out: np.ndarray,
    tan_out: np.ndarray,
) -> None:
    """xi*(s) (k, 3) [m] and unit tangents (k, 3) at arc lengths s (k,) [m] (``Path.position``,
    ``Path.tangent``) of a path in array form."""
    d = PV_DATA
    if kind == PATH_LINE:
        for j in range(s_m.shape[0]):
            s = _arc(values, s_m[j])
            for a in range(3):
                pos_out[j, a] = values[d + a] + s * values[d + 3 + a]
                tan_out[j, a] = values[d + 3 + a]
    elif kind == PATH_HELIX:
        radius, start, per_m, climb = values[d + 3], values[d + 4], values[d + 5], values[d + 6]
        horizontal = radius * per_m
        for j in range(s_m.shape[0]):
            s = _arc(values, s_m[j])
            a = start + per_m * s
            pos_out[j, 0] = values[d] + radius * math.cos(a)
            pos_out[j, 1] = values[d + 1] + radius * math.sin(a)
            pos_out[j, 2] = values[d + 2] + climb * s
            tan_out[j, 0] = -horizontal * math.sin(a)
            tan_out[j, 1] = horizontal * math.cos(a)
            tan_out[j, 2] = climb
    else:  # PATH_TABLE
        arcs = np.empty(s_m.shape[0])
        for j in range(s_m.shape[0]):
            arcs[j] = _arc(values, s_m[j])
        arc_table_kernel.evaluate(grid_pos, grid_tan, values[d], arcs, pos_out, tan_out)


@njit(cache=True)
def path_arcs(s_m: float, ds_m: float, lookahead_m: float) -> np.ndarray:
    """Arc lengths (3 + 2 TURN_SAMPLES,) [m] the update evaluates: s, s -+ ds (heading and its
    rate), then s + d_j -+ ds at each turn-limit sample d_j (``turn_speed_limit``)."""
    arcs = np.empty(3 + 2 * TURN_SAMPLES)
    arcs[0], arcs[1], arcs[2] = s_m, s_m - ds_m, s_m + ds_m
    step = lookahead_m / (TURN_SAMPLES - 1)
    for j in range(TURN_SAMPLES):
        ahead = s_m + j * step
        arcs[3 + 2 * j] = ahead - ds_m
        arcs[4 + 2 * j] = ahead + ds_m
    return arcs


@njit(cache=True)
def turn_speed_limit(tangents: np.ndarray, ds_m: float, lookahead_m: float, accel_m_s2: float) -> float:
    """Cap on nu* [m/s] from the unit tangents at ``path_arcs`` (``objectives.turn_speed_limit``,
    ``ControllerParams.turn_acceleration_max_m_s2``); inf when off or on straight paths."""
    limit = math.inf
    if accel_m_s2 <= 0.0:
        return limit
    step = lookahead_m / (TURN_SAMPLES - 1)
    for j in range(TURN_SAMPLES):
        t1, t2 = tangents[3 + 2 * j], tangents[4 + 2 * j]
        turn = abs(_wrap(math.atan2(t2[1], t2[0]) - math.atan2(t1[1], t1[0])))
        level = 0.5 * (math.hypot(t1[0], t1[1]) + math.hypot(t2[0], t2[1]))
        curvature = level * turn / (2.0 * ds_m)
        if curvature > 0.0:
            limit = min(limit, math.sqrt(accel_m_s2 * (1.0 / curvature + 2.0 * j * step)))
    return limit


@njit(cache=True)
def _projected(
    kind: int,
    values: np.ndarray,
    grid_pos: np.ndarray,
    grid_tan: np.ndarray,
    point: np.ndarray,
    s: float,
    low: float,
    high: float,
    k: np.ndarray,
    scratch_s: np.ndarray,
    pos: np.ndarray,
    tan: np.ndarray,
) -> tuple[float, bool]:
    """Projection iterations s <- s + t(s) . (p - xi*(s)) kept in [low, high]
    (``ClosestPointTracker._projected``); (s, settled)."""
    for _ in range(int(k[K_TRACKER_ITERATIONS])):
        scratch_s[0] = s
        path_points(kind, values, grid_pos, grid_tan, scratch_s, pos, tan)
        step = tan[0, 0] * (point[0] - pos[0, 0])
        step += tan[0, 1] * (point[1] - pos[0, 1])
        step += tan[0, 2] * (point[2] - pos[0, 2])
        s = min(high, max(low, s + step))
        if abs(step) < k[K_TRACKER_TOLERANCE]:
            return s, True
    return s, False


@njit(cache=True)
def _sampled(
    kind: int,
    values: np.ndarray,
    grid_pos: np.ndarray,
    grid_tan: np.ndarray,
    point: np.ndarray,
    low: float,
    high: float,
    k: np.ndarray,
) -> float:
    """Closest of samples every tracker step in [low, high], refined on the parabola through it
    and its neighbours (``ClosestPointTracker._sampled``)."""
    count = max(3, int(math.ceil((high - low) / k[K_TRACKER_STEP])) + 1)
    step = (high - low) / (count - 1)
    samples = np.empty(count)
    for j in range(count):
        samples[j] = j * step + low
    samples[count - 1] = high
    pos = np.empty((count, 3))
    tan = np.empty((count, 3))
    path_points(kind, values, grid_pos, grid_tan, samples, pos, tan)
    distance_sq = np.empty(count)
    best = 0
    for j in range(count):
        dx, dy, dz = pos[j, 0] - point[0], pos[j, 1] - point[1], pos[j, 2] - point[2]
        distance_sq[j] = dx * dx + dy * dy + dz * dz
        if distance_sq[j] < distance_sq[best]:
            best = j
    s = samples[best]
    if 0 < best < count - 1:
        below, mid, above = distance_sq[best - 1], distance_sq[best], distance_sq[best + 1]
        curvature = below - 2.0 * mid + above
        if curvature > 0.0:
            s += 0.5 * (samples[1] - samples[0]) * (below - above) / curvature
    return s


@njit(cache=True)
def track(
    kind: int,
    values: np.ndarray,
    grid_pos: np.ndarray,
    grid_tan: np.ndarray,
    point: np.ndarray,
    s_prev: float,
    k: np.ndarray,
) -> float:
    """Closest-point s [m] (IV-C) within the window around ``s_prev`` [m]
    (``ClosestPointTracker.update`` after its first call)."""
    low, high = s_prev - k[K_TRACKER_WINDOW], s_prev + k[K_TRACKER_WINDOW]
    if values[PV_CLOSED] == 0.0:
        low, high = max(low, 0.0), min(high, values[PV_LENGTH])
    scratch_s = np.empty(1)
    pos = np.empty((1, 3))
    tan = np.empty((1, 3))
    s, settled = _projected(
        kind, values, grid_pos, grid_tan, point, s_prev, low, high, k, scratch_s, pos, tan
    )
    if not settled:
        start = _sampled(kind, values, grid_pos, grid_tan, point, low, high, k)
        s, _ = _projected(kind, values, grid_pos, grid_tan, point, start, low, high, k, scratch_s, pos, tan)
    return s


@njit(cache=True)
def _held(t_s: float, hold_s: float, peak: float, stamp_s: float) -> float:
    """One component of ``avoidance.ForceHold.value``."""
    if hold_s == 0.0:
        return peak
    return peak * min(max(1.0 - (t_s - stamp_s) / hold_s, 0.0), 1.0)


@njit(cache=True)
def ingest_scan(
    t_s: float,
    vehicle: int,
    yaw_rad: float,
    range_m: np.ndarray,
    azimuth_rad: np.ndarray,
    elevation_rad: np.ndarray,
    k: np.ndarray,
    peak: np.ndarray,
    stamp_s: np.ndarray,
    pos: np.ndarray,
    payload: np.ndarray,
) -> None:
    """Fictitious force (9) of one scan of ``vehicle`` (sensor frame, rotated by its heading
    ``yaw_rad``), offered to the hold ``peak``, ``stamp_s`` (n, HOLD_SIZE) in place. Returns
    near the other vehicles ``pos`` (n, 3) or the payload (3,) [m] are dropped
    (``avoidance.teammate_returns``)."""
    range_min, range_max = k[K_RANGE_MIN], k[K_RANGE_MAX]
    radius_sq = k[K_TEAMMATE_RADIUS] * k[K_TEAMMATE_RADIUS]
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    lon = 0.0
    lat = 0.0
    ver = 0.0
    for b in range(range_m.shape[0]):
        d = range_m[b]
        if d <= range_max:  # D_k of (9) is 0 beyond D_max
            cos_elevation = math.cos(elevation_rad[b])
            if radius_sq > 0.0:
                fx = d * cos_elevation * math.cos(azimuth_rad[b])
                fy = d * cos_elevation * math.sin(azimuth_rad[b])
                hit_x = pos[vehicle, 0] + c * fx - s * fy
                hit_y = pos[vehicle, 1] + s * fx + c * fy
                hit_z = pos[vehicle, 2] + d * math.sin(elevation_rad[b])
                teammate = (hit_x - payload[0]) ** 2 + (hit_y - payload[1]) ** 2 + (
                    hit_z - payload[2]
                ) ** 2 < radius_sq
                for j in range(pos.shape[0]):
                    if j != vehicle and not teammate:
                        teammate = (hit_x - pos[j, 0]) ** 2 + (hit_y - pos[j, 1]) ** 2 + (
                            hit_z - pos[j, 2]
                        ) ** 2 < radius_sq
                if teammate:
                    continue
            # Closer than D_min: ControllerParams.near_return_weight (the paper's 0 hides close obstacles).
            weight = (range_max - d) / (range_max - range_min) if d >= range_min else k[K_NEAR_WEIGHT]
            lon += weight * math.cos(azimuth_rad[b]) * cos_elevation
            lat += weight * math.sin(azimuth_rad[b]) * cos_elevation
            ver += weight * math.sin(elevation_rad[b])
    f_lon, f_lat, f_ver = k[K_GAIN_LON] * lon, k[K_GAIN_LAT] * lat, k[K_GAIN_VER] * ver
    force = np.empty(HOLD_SIZE)
    force[0] = c * f_lon - s * f_lat  # varsigma_i = R(psi_i) FF_i
    force[1] = s * f_lon + c * f_lat
    force[2] = f_ver
    force[3] = c * 0.0 - s * f_lat  # F_lon discarded before the rotation for (10)
    force[4] = s * 0.0 + c * f_lat
    force[5] = f_ver
    force[6] = f_lon
    hold_s = k[K_HOLD]
    for a in range(HOLD_SIZE):
        if hold_s == 0.0 or abs(force[a]) >= abs(_held(t_s, hold_s, peak[vehicle, a], stamp_s[vehicle, a])):
            peak[vehicle, a] = force[a]
            stamp_s[vehicle, a] = t_s


@njit(cache=True)
def _wrap(angle_rad: float) -> float:
    """Angle wrapped to (-pi, pi] (``objectives.wrap_angles``)."""
    return math.pi - np.mod(math.pi - angle_rad, 2.0 * math.pi)


@njit(cache=True)
def _pseudo_inverse(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """``nullspace.pseudo_inverse`` (12): damped least squares, sigma / (sigma^2 + lambda^2)."""
    u, sigma, vt = np.linalg.svd(jacobian, full_matrices=False)
    rows, cols = jacobian.shape
    pinv = np.zeros((cols, rows))
    floor = RANK_TOLERANCE * sigma[0] if sigma.shape[0] > 0 else 0.0
    for m in range(sigma.shape[0]):
        if sigma[m] > floor:
            inverse = sigma[m] / (sigma[m] * sigma[m] + damping * damping)
            for c in range(cols):
                for r in range(rows):
                    pinv[c, r] += vt[m, c] * inverse * u[r, m]
    return pinv


@njit(cache=True)
def _activation(distance_m: float, distance_min_m: float, band_m: float) -> float:
    """Weight of a pair's task-1 row (``tasks.task1_activation``): 1 at and below d_min, 0 from
    d_min + band, a C1 smooth step between."""
    u = min(max((distance_min_m + band_m - distance_m) / band_m, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


@njit(cache=True)
def _saturate(v_c: np.ndarray, speed_limit_m_s: float, yaw_rate_limit_rad_s: float) -> None:
    """``nullspace.saturate`` in place: the fleet's v_c scaled so no vehicle exceeds the speed
    limit (directions kept), each psi-dot clipped."""
    n = v_c.shape[0]
    fastest = 0.0
    for i in range(n):
        fastest = max(fastest, math.sqrt(v_c[i, 0] ** 2 + v_c[i, 1] ** 2 + v_c[i, 2] ** 2))
    scale = speed_limit_m_s / fastest if fastest > speed_limit_m_s else 1.0
    for i in range(n):
        for a in range(3):
            v_c[i, a] *= scale
        v_c[i, 3] = min(max(v_c[i, 3], -yaw_rate_limit_rad_s), yaw_rate_limit_rad_s)


@njit(cache=True)
def update(
    t_s: float,
    pos: np.ndarray,
    vel: np.ndarray,
    yaw: np.ndarray,
    payload: np.ndarray,
    payload_vel: np.ndarray,
    cable_force_n: np.ndarray,
    rho: np.ndarray,
    force_gain_n: np.ndarray,
    offsets_m: np.ndarray,
    offset_rates_m_s: np.ndarray,
    mode: int,
    s_m: float,
    given_pos: np.ndarray,
    given_tan: np.ndarray,
    kind: int,
    values: np.ndarray,
    grid_pos: np.ndarray,
    grid_tan: np.ndarray,
    k: np.ndarray,
    j2_pinv: np.ndarray,
    pairs: np.ndarray,
    filter_buffer: np.ndarray,
    filter_sum: np.ndarray,
    filter_counters: np.ndarray,
    peak: np.ndarray,
    stamp_s: np.ndarray,
    memory: np.ndarray,
    v_c: np.ndarray,
    result: np.ndarray,
    force_world: np.ndarray,
    flexed: np.ndarray,
    active: np.ndarray,
) -> None:
    """One controller step (``NsbController.update`` after the scans are ingested).

    Inputs as there ((n, 3) positions [m], velocities [m/s], (n,) headings [rad], payload (3,)
    [m] and (3,) [m/s], cable force norms (n,) [N]), rho (n,), k_w,2 of (7) per vehicle (n,)
    [1/N], formation offsets and their rates
    (n, 2) [m], [m/s] at t. ``mode`` TRACK: s from the tracker in the window around ``s_m``;
    GIVEN: ``s_m`` and ``given_pos``, ``given_tan`` at ``path_arcs``. Updates the force filter
    (``filter_*``) and ``memory`` (MEMORY_SIZE,) in place; writes v_c (n, 4)
    (saturated), ``result``, varsigma_i (n, 3) and the flex / active-pair masks.
    """
    n = pos.shape[0]
    n_pairs = pairs.shape[0]

    # h = mean - payload (III-B); h-dot from the velocities.
    mean = np.zeros(3)
    mean_vel = np.zeros(3)
    for i in range(n):
        for a in range(3):
            mean[a] += pos[i, a]
            mean_vel[a] += vel[i, a]
    relative = np.empty((n, 3))
    h_rate = np.empty(3)
    for a in range(3):
        mean[a] /= n
        h_rate[a] = mean_vel[a] / n - payload_vel[a]
        for i in range(n):
            relative[i, a] = pos[i, a] - mean[a]
    # Swing damping: h_xy less its low-pass (objectives.SwingLowPass).
    started = memory[M_STARTED] != 0.0
    since_s = t_s - memory[M_TIME] if started else 0.0
    swing = np.zeros(3)
    for a in range(2):
        h = mean[a] - payload[a]
        if not started:
            memory[M_SWING + a] = h
        else:
            step = 1.0 - math.exp(-since_s / k[K_SWING_WASHOUT])
            memory[M_SWING + a] += step * (h - memory[M_SWING + a])
        swing[a] = h - memory[M_SWING + a]
    # h-dot through two first-order stages (objectives.RateLowPass).
    if k[K_SWING_RATE_FILTER] > 0.0:
        step = 1.0 - math.exp(-since_s / k[K_SWING_RATE_FILTER])
        for a in range(3):
            if not started:
                memory[M_SWING_RATE + a] = h_rate[a]
                memory[M_SWING_RATE + 3 + a] = h_rate[a]
            else:
                first = memory[M_SWING_RATE + a] + step * (h_rate[a] - memory[M_SWING_RATE + a])
                memory[M_SWING_RATE + a] = first
                memory[M_SWING_RATE + 3 + a] += step * (first - memory[M_SWING_RATE + 3 + a])
            h_rate[a] = memory[M_SWING_RATE + 3 + a]
    memory[M_TIME] = t_s
    memory[M_STARTED] = 1.0

    # Moving average of the cable force norms (IV-A), as objectives.MovingAverage.
    window = filter_buffer.shape[0]
    index = filter_counters[1]
    for i in range(n):
        filter_sum[i] += cable_force_n[i] - filter_buffer[index, i]
        filter_buffer[index, i] = cable_force_n[i]
    index = (index + 1) % window
    filter_counters[1] = index
    filter_counters[0] = min(filter_counters[0] + 1, window)
    if index == 0:
        # Re-sum once per wrap so round-off of the running sum does not accumulate.
        for i in range(n):
            total = 0.0
            for w in range(window):
                total += filter_buffer[w, i]
            filter_sum[i] = total
    force = np.empty(n)
    force_total = 0.0
    for i in range(n):
        force[i] = filter_sum[i] / filter_counters[0]
        force_total += force[i]

    # Held fictitious forces (9) at t.
    hold_s = k[K_HOLD]
    lateral_vertical = np.zeros(3)
    frontal = 0.0
    avoiding = False  # some vehicle's held force is non-zero
    for i in range(n):
        for a in range(3):
            force_world[i, a] = _held(t_s, hold_s, peak[i, a], stamp_s[i, a])
            held = _held(t_s, hold_s, peak[i, 3 + a], stamp_s[i, 3 + a])
            lateral_vertical[a] += held
            avoiding = avoiding or held != 0.0
        held = _held(t_s, hold_s, peak[i, 6], stamp_s[i, 6])
        frontal += held
        avoiding = avoiding or held != 0.0

    # Path following (IV-C, eq. 8) and headings (IV-D).
    ds = k[K_HEADING_STEP]
    if mode == TRACK:
        s_m = track(kind, values, grid_pos, grid_tan, payload, s_m, k)
        arcs = path_arcs(s_m, ds, k[K_TURN_LOOKAHEAD])
        points = np.empty((arcs.shape[0], 3))
        tangents = np.empty((arcs.shape[0], 3))
        path_points(kind, values, grid_pos, grid_tan, arcs, points, tangents)
    else:
        points, tangents = given_pos, given_tan
    t0 = tangents[0]
    heading_ref = math.atan2(t0[1], t0[0])
    climb_ref = math.atan2(t0[2], math.hypot(t0[0], t0[1]))
    heading_change = _wrap(
        math.atan2(tangents[2, 1], tangents[2, 0]) - math.atan2(tangents[1, 1], tangents[1, 0])
    )
    heading_per_m = heading_change / (2.0 * ds)
    e0, e1, e2 = payload[0] - points[0, 0], payload[1] - points[0, 1], payload[2] - points[0, 2]
    path_error = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    speed = k[K_SPEED_MAX] / (1.0 + k[K_SPEED_GAIN_1] * math.tanh(k[K_SPEED_GAIN_2] * path_error))
    speed *= 1.0 - k[K_REDUCTION_MAX] * math.tanh(k[K_REDUCTION_SCALE] * max(0.0, -(frontal / n)))
    if values[PV_CLOSED] == 0.0:
        # objectives.end_slowdown_factor
        x = min(1.0, max(0.0, (values[PV_LENGTH] - s_m) / k[K_END_SLOWDOWN]))
        speed *= x * (2.0 - x) if k[K_END_SMOOTH] != 0.0 else x
    speed = min(speed, turn_speed_limit(tangents, ds, k[K_TURN_LOOKAHEAD], k[K_TURN_ACCELERATION]))
    c_climb = math.cos(climb_ref)
    direction = (c_climb * math.cos(heading_ref), c_climb * math.sin(heading_ref), math.sin(climb_ref))
    demand = np.empty(4 * n + 3)
    reference = np.empty(3)
    offset = np.empty(3)
    for a in range(3):
        # (10): xi*_new = xi*(s) + K_xi,1 tanh(K_xi,2 varsigma-bar) (frontal part discarded).
        offset[a] = k[K_OFFSET_GAIN + a] * math.tanh(k[K_OFFSET_FORCE_GAIN + a] * (lateral_vertical[a] / n))
    # Across the path only (avoidance.offset_across_path): the per-axis tanh turns a force off
    # the world axes, and the part of the offset along the path held the fleet back.
    along = offset[0] * direction[0] + offset[1] * direction[1] + offset[2] * direction[2]
    along *= k[K_OFFSET_ACROSS]
    for a in range(3):
        offset[a] -= along * direction[a]
        reference[a] = points[0, a] + offset[a]
        result[R_PATH_POINT + a] = points[0, a]
        result[R_OFFSET + a] = offset[a]
        result[R_REFERENCE + a] = reference[a]
    # Integral of the path error across the path (objectives.PathIntegral): horizontal, normal to
    # the heading, and vertical; saturated as the proportional term is; held while the avoidance
    # acts (its offset (10) moves the reference, and what it integrated there would push on).
    across = (-math.sin(heading_ref), math.cos(heading_ref))
    errors = (
        across[0] * (reference[0] - payload[0]) + across[1] * (reference[1] - payload[1]),
        reference[2] - payload[2],
    )
    correction = np.zeros(2)
    bound = k[K_PATH_INTEGRAL_LIMIT] / k[K_PATH_INTEGRAL] if k[K_PATH_INTEGRAL] > 0.0 else 0.0
    for j in range(2):
        scale = k[K_PATH_GAIN_2 + 2 * j]
        integral = memory[M_PATH_INTEGRAL + j]
        if not avoiding:
            integral += since_s * math.tanh(scale * errors[j]) / scale
        integral = min(bound, max(-bound, integral))
        memory[M_PATH_INTEGRAL + j] = integral
        correction[j] = k[K_PATH_INTEGRAL] * integral
    integral_term = (correction[0] * across[0], correction[0] * across[1], correction[1])
    for a in range(3):
        # Payload rows of (14): v* + K_l,1 tanh(K_l,2 (xi*_new - xi_l)) + integral + swing terms.
        demand[3 * n + a] = (
            speed * direction[a]
            + k[K_PATH_GAIN + a] * math.tanh(k[K_PATH_GAIN_2 + a] * (reference[a] - payload[a]))
            + integral_term[a]
            + k[K_SWING] * h_rate[a]
            - k[K_SWING_DAMPING] * swing[a]
        )

    # The tilt term of (7) (objectives.tilt_slope): the slope s the share errors ask for,
    # low-passed from its first value (objectives.RateLowPass, two stages).
    tilt_x, tilt_y = 0.0, 0.0
    tilt_gain = 0.0
    if k[K_TILT_GAIN] > 0.0:
        slope_x, slope_y = 0.0, 0.0
        if force_total > 0.0:
            depth = max(mean[2] - payload[2], TILT_DEPTH_MIN_M)
            # (7)'s own low-frequency gain on the tilt (objectives.tilt_gain_top_up).
            m_xx, m_yy, m_xy = 0.0, 0.0, 0.0
            own = 0.0
            for i in range(n):
                m_xx += rho[i] * offsets_m[i, 0] * offsets_m[i, 0]
                m_yy += rho[i] * offsets_m[i, 1] * offsets_m[i, 1]
                m_xy += rho[i] * offsets_m[i, 0] * offsets_m[i, 1]
                own += force_gain_n[i]
            half_gap = 0.5 * (m_xx - m_yy)
            widest = 0.5 * (m_xx + m_yy) + math.sqrt(half_gap * half_gap + m_xy * m_xy)
            own *= k[K_FORMATION_GAIN] * k[K_FORMATION_GAIN_2] * k[K_ALTITUDE_GAIN] * force_total * depth
            own /= n * widest
            tilt_gain = max(0.0, k[K_TILT_GAIN] - own)
            for i in range(n):
                excess = force[i] - rho[i] * force_total
                slope_x += excess * offsets_m[i, 0]
                slope_y += excess * offsets_m[i, 1]
            slope_x /= force_total * depth
            slope_y /= force_total * depth
        if not started:
            memory[M_TILT], memory[M_TILT + 1] = slope_x, slope_y
            memory[M_TILT + 2], memory[M_TILT + 3] = slope_x, slope_y
        else:
            tau = k[K_TILT_FILTER]
            step = 1.0 - math.exp(-since_s / tau) if tau > 0.0 else 1.0
            memory[M_TILT] += step * (slope_x - memory[M_TILT])
            memory[M_TILT + 1] += step * (slope_y - memory[M_TILT + 1])
            memory[M_TILT + 2] += step * (memory[M_TILT] - memory[M_TILT + 2])
            memory[M_TILT + 3] += step * (memory[M_TILT + 1] - memory[M_TILT + 3])
        tilt_x, tilt_y = memory[M_TILT + 2], memory[M_TILT + 3]

    # Formation (IV-B) with flex (11) and load distribution (7). The desired relative altitude
    # of (7) moves with xi_r,z itself; its rate is taken as 0 (its error drives it) but for the
    # tilt term, K_r,1 tanh(-b r_i . s-bar / K_r,1).
    r_form, r_alt, r_head = r_formation_error(n), r_altitude_error(n), r_heading_error(n)
    gain, gain_2 = k[K_FORMATION_GAIN], k[K_FORMATION_GAIN_2]
    for i in range(n):
        fx, fy = force_world[i, 0], force_world[i, 1]
        # Paper-notes (11): the condition is varsigma_i,xy^T xi_r,i,xy < 0.
        flexed[i] = fx * relative[i, 0] + fy * relative[i, 1] < 0.0
        inward = 1.0 if flexed[i] else 0.0
        error_x = offsets_m[i, 0] + k[K_FLEX] * fx * inward - relative[i, 0]
        error_y = offsets_m[i, 1] + k[K_FLEX] * fy * inward - relative[i, 1]
        excess_n = force[i] / rho[i] - force_total
        altitude = relative[i, 2] - k[K_ALTITUDE_GAIN] * math.tanh(force_gain_n[i] * excess_n)
        error_z = altitude - relative[i, 2]
        demand[3 * i] = offset_rates_m_s[i, 0] + gain * math.tanh(gain_2 * error_x)
        demand[3 * i + 1] = offset_rates_m_s[i, 1] + gain * math.tanh(gain_2 * error_y)
        tilt_rate = 0.0
        if tilt_gain > 0.0:
            lean = offsets_m[i, 0] * tilt_x + offsets_m[i, 1] * tilt_y
            tilt_rate = gain * math.tanh(-tilt_gain * lean / gain)
        demand[3 * i + 2] = tilt_rate + gain * math.tanh(gain_2 * error_z)
        result[r_form + i] = math.sqrt(error_x * error_x + error_y * error_y)
        result[r_alt + i] = error_z
        heading_error = _wrap(heading_ref - yaw[i])
        result[r_head + i] = heading_error
        demand[3 * n + 3 + i] = heading_per_m * speed + k[K_HEADING_GAIN] * math.tanh(
            k[K_HEADING_GAIN_2] * heading_error
        )

    # v_c^(2) = J_2^+ demand (14).
    v_task2 = np.zeros(4 * n)
    for r in range(4 * n):
        total = 0.0
        for c in range(4 * n + 3):
            total += j2_pinv[r, c] * demand[c]
        v_task2[r] = total

    # Task 1 (15), error d_min + band - d (desired minus actual: the printed d - d_min attracts),
    # rows of the pairs closer than d_min + band, each weighted by its smooth activation.
    r_dist, r_derr = r_pair_distance(n), r_distance_error(n)
    d_min, band = k[K_DISTANCE_MIN], k[K_DISTANCE_BAND]
    weight = np.zeros(n_pairs)
    n_active = 0
    for p in range(n_pairs):
        i, j = pairs[p, 0], pairs[p, 1]
        dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
        distance = math.sqrt(dx * dx + dy * dy)
        result[r_dist + p] = distance
        active[p] = distance < d_min + band
        result[r_derr + p] = d_min + band - distance if active[p] else 0.0
        if active[p]:
            weight[p] = _activation(distance, d_min, band)
            n_active += 1
    for r in range(4 * n):
        v_c[r // 4, r % 4] = v_task2[r]
    if n_active > 0:
        # W J_d of (4)-(5) for the active pairs; x direction where the pair coincides.
        jacobian1 = np.zeros((n_active, 4 * n))
        error1 = np.empty(n_active)
        row = 0
        for p in range(n_pairs):
            if not active[p]:
                continue
            i, j = pairs[p, 0], pairs[p, 1]
            dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
            distance = result[r_dist + p]
            if distance < k[K_COINCIDENT]:
                ux, uy = 1.0, 0.0
            else:
                ux, uy = dx / distance, dy / distance
            w = weight[p]
            jacobian1[row, 4 * i] = w * ux
            jacobian1[row, 4 * i + 1] = w * uy
            jacobian1[row, 4 * j] = -w * ux
            jacobian1[row, 4 * j + 1] = -w * uy
            error1[row] = w * k[K_DISTANCE_GAIN] * result[r_derr + p]
            row += 1
        jacobian1_pinv = _pseudo_inverse(jacobian1, k[K_DAMPING])
        # v_c = J_1^+ K_d d~ + (I - J_1^+ J_1) v_c^(2) (13), (15).
        task1_rate = np.zeros(n_active)
        for r in range(n_active):
            for c in range(4 * n):
                task1_rate[r] += jacobian1[r, c] * v_task2[c]
        for c in range(4 * n):
            v1 = 0.0
            task1_correction = 0.0  # a float: ``correction`` above is the path integral's array
            for r in range(n_active):
                v1 += jacobian1_pinv[c, r] * error1[r]
                task1_correction += jacobian1_pinv[c, r] * task1_rate[r]
            v_c[c // 4, c % 4] = v1 + v_task2[c] - task1_correction
    _saturate(v_c, k[K_SPEED_LIMIT], k[K_YAW_RATE_LIMIT])

    r_force, r_shares = r_filtered_force(n), r_measured_shares(n)
    for i in range(n):
        result[r_force + i] = force[i]
        result[r_shares + i] = force[i] / force_total if force_total > 0.0 else 0.0
    result[R_S] = s_m
    result[R_PATH_ERROR] = path_error
    result[R_SPEED] = speed
    result[R_HEADING_REF] = heading_ref
    result[R_CLIMB_REF] = climb_ref
