"""Null-space-based formation controller (Sections III-V), run at 60 Hz.

Inputs are in the ENU world frame [m, m/s], headings from +x counter-clockwise [rad]. The output
v_c (n, 4) holds per vehicle [x', y', z'] (ENU [m/s]) and psi' [rad/s].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nsb_transport.control import avoidance, nullspace, objectives, tasks
from nsb_transport.control import controller_kernel as ck
from nsb_transport.control.controller_params import TABLE_I_CABLE_STIFFNESS_N_M, ControllerParams
from nsb_transport.control.objectives import Formation, LoadShares
from nsb_transport.paths.paths import Path, PathArrays
from nsb_transport.paths.tracker import ClosestPointTracker

Scan = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class ControllerStatus:
    """Task errors and internal references of one update (ENU, SI units)."""

    t_s: float
    s_m: float
    """Closest-point arc length s(t) [m]."""
    path_point_m: np.ndarray
    """xi*(s(t)) (3,) [m]."""
    path_reference_m: np.ndarray
    """xi*_new of (10) (3,) [m]: path point shifted by the fictitious forces."""
    path_error_m: float
    """||xi_l - xi*(s(t))|| [m] of (8)."""
    speed_m_s: float
    """nu* [m/s] of (8), after the optional reductions."""
    heading_reference_rad: float
    """psi*(s(t)) [rad]."""
    climb_reference_rad: float
    """theta*(s(t)) [rad]."""
    formation_error_m: np.ndarray
    """||xi*_r,i,xy,new - xi_r,i,xy|| (n,) [m]."""
    altitude_error_m: np.ndarray
    """xi*_r,i,z - xi_r,i,z (n,) [m] of (7)."""
    heading_error_rad: np.ndarray
    """psi* - psi_i (n,) [rad], wrapped."""
    pair_distance_m: np.ndarray
    """d_ij (n(n-1)/2,) [m] for all pairs i < j (order of ``tasks.vehicle_pairs``)."""
    distance_error_m: np.ndarray
    """d~_ij (n(n-1)/2,) [m] of (15): d_min + band - d_ij when active, else 0."""
    active_pairs: np.ndarray
    """(k, 2) int: pairs closer than d_min + band (rows of J_1, ``distance_band_m``)."""
    load_shares: np.ndarray
    """rho (n,) in force at t."""
    filtered_force_n: np.ndarray
    """Moving-average cable force norms (n,) [N]."""
    measured_shares: np.ndarray
    """f_i / sum f (n,) (zeros while no force is measured)."""
    path_offset_m: np.ndarray
    """K_xi,1 tanh(K_xi,2 varsigma-bar) (3,) [m] of (10)."""
    fictitious_force_world: np.ndarray
    """varsigma_i (n, 3) as held from the scans (``force_hold_s``), ENU axes; 0 without obstacle."""
    flexed: np.ndarray
    """(n,) bool: vehicles whose formation offset (11) modified."""


def kernel_constants(
    params: ControllerParams,
    tracker: ClosestPointTracker,
    swing_damping_gain_1_s: float,
    swing_rate_filter_s: float,
    tilt_gain_1_s: float,
) -> np.ndarray:
    """The constants array of ``controller_kernel`` (CONSTANTS_SIZE,) from the parameters, the
    closest-point tracker's settings, the h-dot filter in use (``NsbController``: 0 on a line),
    the swing damping in use (``NsbController``: 0 off a line) and the tilt term's b in use
    (``NsbController``: raised for light loads) (units as in ControllerParams)."""
    p = params
    k = np.zeros(ck.CONSTANTS_SIZE)
    k[ck.K_SPEED_MAX] = p.speed_max_m_s
    k[ck.K_SPEED_GAIN_1] = p.speed_gain_1
    k[ck.K_SPEED_GAIN_2] = p.speed_gain_2_1_m
    k[ck.K_PATH_GAIN : ck.K_PATH_GAIN + 3] = p.path_gain_m_s
    k[ck.K_PATH_GAIN_2 : ck.K_PATH_GAIN_2 + 3] = p.path_gain_2_1_m
    k[ck.K_SWING] = p.swing_rate_gain
    k[ck.K_END_SLOWDOWN] = p.end_slowdown_distance_m
    k[ck.K_END_SMOOTH] = 1.0 if p.end_slowdown_profile == "smooth" else 0.0
    k[ck.K_SWING_RATE_FILTER] = swing_rate_filter_s
    k[ck.K_TILT_GAIN] = tilt_gain_1_s
    k[ck.K_TILT_FILTER] = p.share_tilt_filter_s
    k[ck.K_HEADING_STEP] = p.heading_rate_step_m
    k[ck.K_FORMATION_GAIN] = p.formation_gain_m_s
    k[ck.K_FORMATION_GAIN_2] = p.formation_gain_2_1_m
    k[ck.K_ALTITUDE_GAIN] = p.altitude_gain_m
    k[ck.K_DISTANCE_BAND] = p.distance_band_m
    k[ck.K_HEADING_GAIN] = p.heading_gain_rad_s
    k[ck.K_HEADING_GAIN_2] = p.heading_gain_2_1_rad
    k[ck.K_DISTANCE_MIN] = p.distance_min_m
    k[ck.K_DISTANCE_GAIN] = p.distance_gain_1_s
    k[ck.K_DAMPING] = p.pinv_damping
    k[ck.K_COINCIDENT] = p.coincident_distance_m
    k[ck.K_RANGE_MIN] = p.lidar_range_min_m
    k[ck.K_RANGE_MAX] = p.lidar_range_max_m
    k[ck.K_GAIN_LON] = p.force_gain_lon
    k[ck.K_GAIN_LAT] = p.force_gain_lat
    k[ck.K_GAIN_VER] = p.force_gain_ver
    k[ck.K_OFFSET_GAIN : ck.K_OFFSET_GAIN + 3] = p.path_offset_gain_m
    k[ck.K_OFFSET_FORCE_GAIN : ck.K_OFFSET_FORCE_GAIN + 3] = p.path_offset_force_gain
    k[ck.K_HOLD] = p.force_hold_s
    k[ck.K_FLEX] = p.flex_gain_m
    k[ck.K_REDUCTION_MAX] = p.speed_reduction_max
    k[ck.K_REDUCTION_SCALE] = p.speed_reduction_force_scale
    k[ck.K_TRACKER_WINDOW] = tracker.window_m
    k[ck.K_TRACKER_STEP] = tracker.step_m
    k[ck.K_TRACKER_ITERATIONS] = tracker.iterations
    k[ck.K_TRACKER_TOLERANCE] = tracker.tolerance_m
    k[ck.K_SPEED_LIMIT] = p.speed_limit_m_s
    k[ck.K_YAW_RATE_LIMIT] = p.yaw_rate_limit_rad_s
    k[ck.K_TEAMMATE_RADIUS] = p.teammate_filter_radius_m
    k[ck.K_NEAR_WEIGHT] = p.near_return_weight
    k[ck.K_TURN_ACCELERATION] = p.turn_acceleration_max_m_s2
    k[ck.K_TURN_LOOKAHEAD] = p.turn_lookahead_m
    k[ck.K_SWING_DAMPING] = swing_damping_gain_1_s
    k[ck.K_SWING_WASHOUT] = p.swing_washout_s
    k[ck.K_PATH_INTEGRAL] = p.path_integral_gain_1_s2
    k[ck.K_PATH_INTEGRAL_LIMIT] = p.path_integral_limit_m_s
    k[ck.K_OFFSET_ACROSS] = 1.0 if p.path_offset_across_path else 0.0
    return k


COLLINEAR_SPAN_RATIO = 0.05
"""A formation whose narrowest extent is below this fraction of its widest is a line: its payload
has a pendulum mode about it, which ``ControllerParams.swing_damping_gain_1_s`` damps."""


class NsbController:
    """v_c = v_c^(1) + (I - J_1^+ J_1) v_c^(2) (13) with task 1 the inter-vehicle distances (15) and
    task 2 formation + payload path + headings (14), saturated (``speed_limit_m_s``).

    ``load_stiffness_n_m`` (n,) [N/m]: S_i of the scheduled (7) (``ControllerParams.load_law``),
    from the composition (``cables.load_stiffness``); ``params.load_stiffness_n_m`` > 0
    overrides it, and without either straight vertical Table I cables' k / (M + 1) is used.
    ``load_mass_kg`` [kg]: the mass the cables hold (payload and a third of the cables' own), for
    the bounce frequency that sets a (``ControllerParams.share_loop_bounce_fraction``); without
    it a is ``share_loop_gain_1_s``, and the tilt term's b is not raised for a light load
    (``ControllerParams.share_tilt_light_load_kg``). The a and b in use are
    ``share_loop_gain_1_s`` and ``share_tilt_gain_1_s`` (attributes).

    ``kernel`` True runs each update in ``controller_kernel``; False in the plain numpy form
    (tasks, objectives, nullspace, avoidance), kept as its reference. Both give the same numbers.
    """

    def __init__(
        self,
        params: ControllerParams,
        n_vehicles: int,
        path: Path,
        formation: Formation,
        rho: LoadShares,
        kernel: bool = True,
        load_stiffness_n_m: np.ndarray | None = None,
        load_mass_kg: float | None = None,
    ) -> None:
        if n_vehicles < 2:
            raise ValueError(f"NsbController: n_vehicles must be >= 2, got {n_vehicles}")
        if formation.n_vehicles != n_vehicles:
            raise ValueError(
                f"NsbController: formation is for {formation.n_vehicles} vehicles, not {n_vehicles}"
            )
        if rho.n_vehicles != n_vehicles:
            raise ValueError(
                f"NsbController: load shares are for {rho.n_vehicles} vehicles, not {n_vehicles}"
            )
        self.params = params
        self.n_vehicles = n_vehicles
        self.path = path
        self.formation = formation
        self.rho = rho
        self._pairs = tasks.vehicle_pairs(n_vehicles)
        if params.load_stiffness_n_m > 0.0:
            stiffness = np.full(n_vehicles, params.load_stiffness_n_m)
        elif load_stiffness_n_m is not None:
            stiffness = np.asarray(load_stiffness_n_m, dtype=float).reshape(n_vehicles)
            if not np.all(np.isfinite(stiffness) & (stiffness > 0.0)):
                raise ValueError(f"NsbController: load_stiffness_n_m must be > 0, got {stiffness}")
        else:
            stiffness = np.full(n_vehicles, TABLE_I_CABLE_STIFFNESS_N_M)
        self.load_stiffness_n_m = stiffness
        self.share_loop_gain_1_s = params.share_loop_gain_1_s
        if load_mass_kg is not None:
            if not (np.isfinite(load_mass_kg) and load_mass_kg > 0.0):
                raise ValueError(f"NsbController: load_mass_kg must be > 0, got {load_mass_kg}")
            bounce_rad_s = float(np.sqrt(stiffness.sum() / load_mass_kg))
            raised = max(params.share_loop_gain_1_s, params.share_loop_bounce_fraction * bounce_rad_s)
            self.share_loop_gain_1_s = min(params.share_loop_gain_max_1_s, raised)
        # A light load's swing is drag-damped and takes a faster tilt (share_tilt_light_load_kg).
        self.share_tilt_gain_1_s = params.share_tilt_gain_1_s
        if load_mass_kg is not None and params.share_tilt_light_load_kg > 0.0:
            lightness = max(1.0, params.share_tilt_light_load_kg / load_mass_kg)
            self.share_tilt_gain_1_s *= min(params.share_tilt_raise_max, lightness)
        # The payload swings as a pendulum about the joints' line only where they lie on one line
        # (two vehicles); elsewhere the damping would only drag the fleet toward a trailing payload.
        start = formation.offsets_m(0.0)
        spans = np.linalg.svd(start - start.mean(axis=0), compute_uv=False)
        collinear = spans[-1] <= COLLINEAR_SPAN_RATIO * spans[0]
        self.swing_damping_gain_1_s = params.swing_damping_gain_1_s if collinear else 0.0
        # The fast modes that an unfiltered h-dot feeds are the web of three or more cables; on a
        # line h-dot is part of the pendulum's damping and passes as printed.
        self.swing_rate_filter_s = 0.0 if collinear else params.swing_rate_filter_s
        if formation.constant:
            offsets = formation.offsets_m(0.0)
            closest = np.min(np.linalg.norm(offsets[self._pairs[:, 0]] - offsets[self._pairs[:, 1]], axis=1))
            # Task 1 acts up to d_min + band: a formation inside it would fight task 1.
            if closest < params.distance_min_m + params.distance_band_m:
                raise ValueError(
                    f"NsbController: formation has vehicles {closest:.3g} m apart, closer than "
                    f"distance_min_m + distance_band_m = {params.distance_min_m + params.distance_band_m}"
                    " (task 1 would fight the formation)"
                )
        # J_2 is constant (III-A, B, D): its pseudo-inverse is computed once.
        self._j2_pinv = np.linalg.pinv(tasks.task2_jacobian(n_vehicles))
        self._tracker = ClosestPointTracker(path, params.tracker_window_m, params.tracker_step_m)
        self.kernel = kernel
        if kernel:
            self._k = kernel_constants(
                params,
                self._tracker,
                self.swing_damping_gain_1_s,
                self.swing_rate_filter_s,
                self.share_tilt_gain_1_s,
            )
            arrays = path.arrays()
            # A path kind the kernel cannot evaluate is tracked and evaluated in Python; the
            # kernel then only reads its length and closedness.
            self._path_in_kernel = arrays is not None
            if arrays is None:
                no_grid = np.zeros((2, 3))
                arrays = PathArrays(-1, np.array([path.length_m, float(path.closed)]), no_grid, no_grid)
            self._path_arrays = arrays
            self._s_m: float | None = None  # s(t) once the tracker's global first search ran
            self._filter_buffer = np.zeros((params.force_filter_window, n_vehicles))
            self._filter_sum = np.zeros(n_vehicles)
            self._filter_counters = np.zeros(2, dtype=np.int64)  # samples held, next index
            self._hold_peak = np.zeros((n_vehicles, ck.HOLD_SIZE))
            self._hold_stamp_s = np.zeros((n_vehicles, ck.HOLD_SIZE))
            self._zero_rates = np.zeros((n_vehicles, 2))
            self._no_points = np.zeros((3, 3))
            self._memory = np.zeros(ck.MEMORY_SIZE)
        else:
            self._force_filter = objectives.MovingAverage(n_vehicles, params.force_filter_window)
            # Held per vehicle: varsigma_i (ENU, 3), varsigma_i without F_lon (ENU, 3), F_lon (1).
            self._force_hold = avoidance.ForceHold(n_vehicles, ck.HOLD_SIZE, params.force_hold_s)
            self._swing_low_pass = objectives.SwingLowPass(params.swing_washout_s)
            self._swing_rate_low_pass = objectives.RateLowPass(self.swing_rate_filter_s, stages=2)
            self._tilt_low_pass = objectives.RateLowPass(params.share_tilt_filter_s, stages=2)
            self._path_integral = objectives.PathIntegral(
                params.path_integral_gain_1_s2,
                params.path_integral_limit_m_s,
                np.asarray(params.path_gain_2_1_m),
            )
            self._path_gain = np.asarray(params.path_gain_m_s)
            self._path_gain_2 = np.asarray(params.path_gain_2_1_m)

    def _force_gains(self, rho: np.ndarray) -> np.ndarray:
        """k_w,2 of (7) per vehicle at shares ``rho`` (n,) [1/N] (``ControllerParams.load_law``)."""
        p = self.params
        return objectives.share_force_gains(
            rho,
            p.load_law,
            p.force_gain_1_n,
            self.share_loop_gain_1_s,
            p.altitude_gain_m,
            p.formation_gain_m_s * p.formation_gain_2_1_m,
            self.load_stiffness_n_m,
        )

    def _ingest_scans(
        self,
        t_s: float,
        scans: Sequence[Scan | None] | None,
        pos: np.ndarray,
        yaw_rad: np.ndarray,
        payload: np.ndarray,
    ) -> None:
        """Fictitious forces (9) of the new scans without the returns of the fleet itself,
        offered to the hold (``force_hold_s``)."""
        if scans is None:
            return
        if len(scans) != self.n_vehicles:
            raise ValueError(
                f"NsbController.update: scans must have {self.n_vehicles} entries, got {len(scans)}"
            )
        p = self.params
        for i, scan in enumerate(scans):
            if scan is None:
                continue
            range_m, azimuth_rad, elevation_rad = (np.asarray(a, dtype=float) for a in scan)
            keep = ~avoidance.teammate_returns(
                range_m,
                azimuth_rad,
                elevation_rad,
                i,
                pos,
                float(yaw_rad[i]),
                payload,
                p.teammate_filter_radius_m,
            )
            range_m, azimuth_rad, elevation_rad = range_m[keep], azimuth_rad[keep], elevation_rad[keep]
            force_sensor = avoidance.fictitious_force(
                range_m,
                azimuth_rad,
                elevation_rad,
                p.lidar_range_min_m,
                p.lidar_range_max_m,
                p.force_gain_lon,
                p.force_gain_lat,
                p.force_gain_ver,
                p.near_return_weight,
            )
            world = avoidance.rotate_by_heading(force_sensor, float(yaw_rad[i]))
            lateral_vertical = avoidance.lateral_vertical_world(force_sensor[None], yaw_rad[i : i + 1])[0]
            self._force_hold.update(t_s, i, np.concatenate((world, lateral_vertical, force_sensor[:1])))

    def update(
        self,
        t_s: float,
        vehicle_pos: np.ndarray,
        vehicle_vel: np.ndarray,
        vehicle_yaw: np.ndarray,
        payload_pos: np.ndarray,
        payload_vel: np.ndarray,
        cable_force_norm_n: np.ndarray,
        scans: Sequence[Scan | None] | None,
    ) -> tuple[np.ndarray, ControllerStatus]:
        """One controller step.

        ``vehicle_pos`` (n, 3) [m], ``vehicle_vel`` (n, 3) [m/s], ``vehicle_yaw`` (n,) [rad],
        ``payload_pos`` (3,) [m], ``payload_vel`` (3,) [m/s], ``cable_force_norm_n`` (n,) [N];
        ``scans``: per vehicle a (range [m], azimuth [rad], elevation [rad]) tuple of (k,) arrays
        in the gimbaled sensor frame, or None when that vehicle has no new scan (``scans`` itself
        may be None). Returns v_c (n, 4) [m/s, m/s, m/s, rad/s] and the status.
        """
        step = self._update_kernel if self.kernel else self._update_plain
        return step(
            t_s, vehicle_pos, vehicle_vel, vehicle_yaw, payload_pos, payload_vel, cable_force_norm_n, scans
        )

    def _update_kernel(
        self,
        t_s: float,
        vehicle_pos: np.ndarray,
        vehicle_vel: np.ndarray,
        vehicle_yaw: np.ndarray,
        payload_pos: np.ndarray,
        payload_vel: np.ndarray,
        cable_force_norm_n: np.ndarray,
        scans: Sequence[Scan | None] | None,
    ) -> tuple[np.ndarray, ControllerStatus]:
        n = self.n_vehicles
        pos = np.ascontiguousarray(vehicle_pos, dtype=float).reshape(n, 3)
        vel = np.ascontiguousarray(vehicle_vel, dtype=float).reshape(n, 3)
        yaw = np.ascontiguousarray(vehicle_yaw, dtype=float).reshape(n)
        payload = np.ascontiguousarray(payload_pos, dtype=float).reshape(3)
        rho = self.rho.at(t_s)
        formation = self.formation
        offsets = np.ascontiguousarray(formation.offsets_m(t_s), dtype=float)
        if formation.constant:
            rates = self._zero_rates
        else:
            rates = np.ascontiguousarray(formation.rates_m_s(t_s), dtype=float)
        if scans is not None:
            if len(scans) != n:
                raise ValueError(f"NsbController.update: scans must have {n} entries, got {len(scans)}")
            for i, scan in enumerate(scans):
                if scan is not None:
                    range_m, azimuth_rad, elevation_rad = (
                        np.ascontiguousarray(a, dtype=float).ravel() for a in scan
                    )
                    if not range_m.shape == azimuth_rad.shape == elevation_rad.shape:
                        raise ValueError(f"NsbController.update: scan {i} has arrays of different shapes")
                    ck.ingest_scan(
                        float(t_s),
                        i,
                        float(yaw[i]),
                        range_m,
                        azimuth_rad,
                        elevation_rad,
                        self._k,
                        self._hold_peak,
                        self._hold_stamp_s,
                        pos,
                        payload,
                    )

        if self._path_in_kernel and self._s_m is not None:
            mode, s, points, tangents = ck.TRACK, self._s_m, self._no_points, self._no_points
        else:
            # First update (global search) or a path without array form: s(t) and the path in Python.
            mode, s = ck.GIVEN, self._tracker.update(payload)
            arcs = ck.path_arcs(s, self.params.heading_rate_step_m, self.params.turn_lookahead_m)
            points, tangents = self.path.position_and_tangent(arcs)
            points, tangents = np.ascontiguousarray(points), np.ascontiguousarray(tangents)
        kind, values, grid_pos, grid_tan = self._path_arrays

        v_c = np.empty((n, 4))
        result = np.empty(ck.result_size(n))
        force_world = np.empty((n, 3))
        flexed = np.empty(n, dtype=bool)
        active = np.empty(len(self._pairs), dtype=bool)
        ck.update(
            float(t_s),
            pos,
            vel,
            yaw,
            payload,
            np.ascontiguousarray(payload_vel, dtype=float).reshape(3),
            np.ascontiguousarray(cable_force_norm_n, dtype=float).reshape(n),
            rho,
            self._force_gains(rho),
            offsets,
            rates,
            mode,
            float(s),
            points,
            tangents,
            kind,
            values,
            grid_pos,
            grid_tan,
            self._k,
            self._j2_pinv,
            self._pairs,
            self._filter_buffer,
            self._filter_sum,
            self._filter_counters,
            self._hold_peak,
            self._hold_stamp_s,
            self._memory,
            v_c,
            result,
            force_world,
            flexed,
            active,
        )
        s = float(result[ck.R_S])
        self._s_m = s
        r_pairs = ck.r_pair_distance(n)
        m = len(self._pairs)
        status = ControllerStatus(
            t_s=float(t_s),
            s_m=s,
            path_point_m=result[ck.R_PATH_POINT : ck.R_PATH_POINT + 3],
            path_reference_m=result[ck.R_REFERENCE : ck.R_REFERENCE + 3],
            path_error_m=float(result[ck.R_PATH_ERROR]),
            speed_m_s=float(result[ck.R_SPEED]),
            heading_reference_rad=float(result[ck.R_HEADING_REF]),
            climb_reference_rad=float(result[ck.R_CLIMB_REF]),
            formation_error_m=result[ck.R_VECTORS : ck.R_VECTORS + n],
            altitude_error_m=result[ck.R_VECTORS + n : ck.R_VECTORS + 2 * n],
            heading_error_rad=result[ck.R_VECTORS + 2 * n : ck.R_VECTORS + 3 * n],
            pair_distance_m=result[r_pairs : r_pairs + m],
            distance_error_m=result[r_pairs + m : r_pairs + 2 * m],
            active_pairs=self._pairs[active],
            load_shares=rho,
            filtered_force_n=result[ck.R_VECTORS + 3 * n : ck.R_VECTORS + 4 * n],
            measured_shares=result[ck.R_VECTORS + 4 * n : ck.R_VECTORS + 5 * n],
            path_offset_m=result[ck.R_OFFSET : ck.R_OFFSET + 3],
            fictitious_force_world=force_world,
            flexed=flexed,
        )
        return v_c, status

    def _update_plain(
        self,
        t_s: float,
        vehicle_pos: np.ndarray,
        vehicle_vel: np.ndarray,
        vehicle_yaw: np.ndarray,
        payload_pos: np.ndarray,
        payload_vel: np.ndarray,
        cable_force_norm_n: np.ndarray,
        scans: Sequence[Scan | None] | None,
    ) -> tuple[np.ndarray, ControllerStatus]:
        p = self.params
        n = self.n_vehicles
        pos = np.asarray(vehicle_pos, dtype=float).reshape(n, 3)
        vel = np.asarray(vehicle_vel, dtype=float).reshape(n, 3)
        yaw = np.asarray(vehicle_yaw, dtype=float).reshape(n)
        payload = np.asarray(payload_pos, dtype=float).reshape(3)
        q = tasks.configuration(pos, yaw)
        relative = pos - pos.mean(axis=0)
        # h = mean - payload (III-B); h-dot from the velocities.
        h_rate = self._swing_rate_low_pass.update(
            t_s, vel.mean(axis=0) - np.asarray(payload_vel, dtype=float).reshape(3)
        )
        swing = np.zeros(3)
        swing[:2] = self._swing_low_pass.update(t_s, pos.mean(axis=0)[:2] - payload[:2])

        force = self._force_filter.update(np.asarray(cable_force_norm_n, dtype=float).reshape(n))
        rho = self.rho.at(t_s)
        self._ingest_scans(t_s, scans, pos, yaw, payload)
        held = self._force_hold.value(t_s)
        force_world, force_lateral_vertical, force_frontal = held[:, :3], held[:, 3:6], held[:, 6]

        # Path following (IV-C, eq. 8) and headings (IV-D).
        s = self._tracker.update(payload)
        ds = p.heading_rate_step_m
        arcs = objectives.path_arcs(s, ds, p.turn_lookahead_m, ck.TURN_SAMPLES)
        points, tangents = self.path.position_and_tangent(arcs)
        path_point = points[0]
        heading_ref, climb_ref = objectives.path_angles(tangents[0])
        heading_change = objectives.wrap_angles(
            np.arctan2(tangents[2, 1], tangents[2, 0]) - np.arctan2(tangents[1, 1], tangents[1, 0])
        )
        heading_per_m = float(heading_change) / (2.0 * ds)
        path_error = float(np.linalg.norm(payload - path_point))
        speed = objectives.desired_speed(p.speed_max_m_s, p.speed_gain_1, p.speed_gain_2_1_m, path_error)
        speed *= avoidance.speed_reduction_factor(
            float(force_frontal.mean()), p.speed_reduction_max, p.speed_reduction_force_scale
        )
        if not self.path.closed:
            speed *= objectives.end_slowdown_factor(
                self.path.length_m - s, p.end_slowdown_distance_m, p.end_slowdown_profile == "smooth"
            )
        speed = min(
            speed,
            objectives.turn_speed_limit(
                tangents[3:],
                2.0 * ds,
                objectives.turn_sample_distances(p.turn_lookahead_m, ck.TURN_SAMPLES),
                p.turn_acceleration_max_m_s2,
            ),
        )
        offset = avoidance.path_offset_from_world(
            force_lateral_vertical, p.path_offset_gain_m, p.path_offset_force_gain
        )
        if p.path_offset_across_path:
            tangent = objectives.path_velocity(1.0, heading_ref, climb_ref)
            offset = avoidance.offset_across_path(offset, tangent)
        reference = path_point + offset
        avoiding = bool(np.any(force_lateral_vertical != 0.0) or np.any(force_frontal != 0.0))
        payload_demand = (
            objectives.path_velocity(speed, heading_ref, climb_ref)
            + self._path_gain * np.tanh(self._path_gain_2 * (reference - payload))
            + self._path_integral.update(t_s, reference - payload, heading_ref, avoiding)
            + p.swing_rate_gain * h_rate
            - self.swing_damping_gain_1_s * swing
        )

        # Formation (IV-B) with flex (11) and load distribution (7). The desired relative
        # altitude of (7) moves with xi_r,z itself; its rate is taken as 0 (its error drives it).
        formation_offsets = self.formation.offsets_m(t_s)
        force_gains = self._force_gains(rho)
        offsets, flexed = avoidance.formation_flex(
            formation_offsets, force_world, relative[:, :2], p.flex_gain_m
        )
        altitude = objectives.desired_relative_altitudes(
            relative[:, 2],
            force,
            rho,
            p.altitude_gain_m,
            force_gains,
        )
        relative_ref = np.column_stack((offsets, altitude))
        altitude_rate = np.zeros(n)
        if self.share_tilt_gain_1_s > 0.0:
            depth_m = max(float(pos[:, 2].mean() - payload[2]), ck.TILT_DEPTH_MIN_M)
            slope = self._tilt_low_pass.update(
                t_s, objectives.tilt_slope(force, rho, formation_offsets, depth_m)
            )
            total_n = float(force.sum())
            tilt_gain = (
                objectives.tilt_gain_top_up(
                    self.share_tilt_gain_1_s,
                    force_gains,
                    rho,
                    formation_offsets,
                    total_n,
                    depth_m,
                    p.formation_gain_m_s * p.formation_gain_2_1_m,
                    p.altitude_gain_m,
                )
                if total_n > 0.0
                else 0.0
            )
            altitude_rate = objectives.tilt_altitude_rates(
                formation_offsets, slope, tilt_gain, p.formation_gain_m_s
            )
        relative_rate_ref = np.column_stack((self.formation.rates_m_s(t_s), altitude_rate))
        relative_error = relative_ref - relative
        relative_demand = relative_rate_ref + p.formation_gain_m_s * np.tanh(
            p.formation_gain_2_1_m * relative_error
        )

        heading_error = objectives.heading_errors(heading_ref, yaw)
        heading_demand = heading_per_m * speed + p.heading_gain_rad_s * np.tanh(
            p.heading_gain_2_1_rad * heading_error
        )

        demand = np.concatenate((relative_demand.ravel(), payload_demand, heading_demand))
        v_task2 = nullspace.task2_velocity(self._j2_pinv, demand)

        # Task 1 (15): error d_min + band - d (desired minus actual; the printed d - d_min
        # attracts), rows of the pairs within the band weighted by their smooth activation.
        distance = tasks.xy_distances(q, self._pairs)
        band_edge = p.distance_min_m + p.distance_band_m
        active = distance < band_edge
        active_pairs = self._pairs[active]
        distance_error = np.where(active, band_edge - distance, 0.0)
        if active_pairs.shape[0] == 0:
            v_c = v_task2.reshape(n, 4)  # J1 empty: its null space is everything (13)
        else:
            weight = tasks.task1_activation(distance[active], p.distance_min_m, p.distance_band_m)
            jacobian1 = weight[:, None] * tasks.distance_jacobian(q, active_pairs, p.coincident_distance_m)
            jacobian1_pinv = nullspace.pseudo_inverse(jacobian1, p.pinv_damping)
            task1_error = weight * distance_error[active]
            v_task1 = nullspace.task1_velocity(jacobian1_pinv, p.distance_gain_1_s, task1_error)
            v_c = nullspace.compose(v_task1, jacobian1, jacobian1_pinv, v_task2).reshape(n, 4)
        v_c = nullspace.saturate(v_c, p.speed_limit_m_s, p.yaw_rate_limit_rad_s)

        total_force = force.sum()
        status = ControllerStatus(
            t_s=float(t_s),
            s_m=s,
            path_point_m=path_point,
            path_reference_m=reference,
            path_error_m=path_error,
            speed_m_s=speed,
            heading_reference_rad=heading_ref,
            climb_reference_rad=climb_ref,
            formation_error_m=np.linalg.norm(relative_error[:, :2], axis=1),
            altitude_error_m=relative_error[:, 2],
            heading_error_rad=heading_error,
            pair_distance_m=distance,
            distance_error_m=distance_error,
            active_pairs=active_pairs,
            load_shares=rho,
            filtered_force_n=force.copy(),
            measured_shares=force / total_force if total_force > 0.0 else np.zeros(n),
            path_offset_m=offset,
            fictitious_force_world=force_world,
            flexed=flexed,
        )
        return v_c, status
