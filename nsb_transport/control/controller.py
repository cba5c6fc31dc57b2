"""Null-space-based formation controller (Sections III-V), run at 60 Hz.

Inputs are in the ENU world frame [m, m/s], headings from +x counter-clockwise [rad]. The output
v_c (n, 4) holds per vehicle [x', y', z'] (ENU [m/s]) and psi' [rad/s].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nsb_transport.control import avoidance, nullspace, objectives, tasks
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.control.objectives import Formation, LoadShares
from nsb_transport.paths.paths import Path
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
    """d~_ij (n(n-1)/2,) [m] of (15): d_ij - d_min when active, else 0."""
    active_pairs: np.ndarray
    """(k, 2) int: pairs closer than d_min (rows of J_1)."""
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


class NsbController:
    """v_c = v_c^(1) + (I - J_1^+ J_1) v_c^(2) (13) with task 1 the inter-vehicle distances (15) and
    task 2 formation + payload path + headings (14)."""

    def __init__(
        self,
        params: ControllerParams,
        n_vehicles: int,
        path: Path,
        formation: Formation,
        rho: LoadShares,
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
        if formation.constant:
            offsets = formation.offsets_m(0.0)
            closest = np.min(np.linalg.norm(offsets[self._pairs[:, 0]] - offsets[self._pairs[:, 1]], axis=1))
            if closest < params.distance_min_m:
                raise ValueError(
                    f"NsbController: formation has vehicles {closest:.3g} m apart, closer than "
                    f"distance_min_m = {params.distance_min_m} (task 1 would fight the formation)"
                )
        # J_2 is constant (III-A, B, D): its pseudo-inverse is computed once.
        self._j2_pinv = np.linalg.pinv(tasks.task2_jacobian(n_vehicles))
        self._tracker = ClosestPointTracker(path, params.tracker_window_m, params.tracker_step_m)
        self._force_filter = objectives.MovingAverage(n_vehicles, params.force_filter_window)
        # Held per vehicle: varsigma_i (ENU, 3), varsigma_i without F_lon (ENU, 3), F_lon (1).
        self._force_hold = avoidance.ForceHold(n_vehicles, 7, params.force_hold_s)
        self._path_gain = np.asarray(params.path_gain_m_s)
        self._path_gain_2 = np.asarray(params.path_gain_2_1_m)

    def _ingest_scans(self, t_s: float, scans: Sequence[Scan | None] | None, yaw_rad: np.ndarray) -> None:
        """Fictitious forces (9) of the new scans, offered to the hold (``force_hold_s``)."""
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
            range_m, azimuth_rad, elevation_rad = scan
            force_sensor = avoidance.fictitious_force(
                range_m,
                azimuth_rad,
                elevation_rad,
                p.lidar_range_min_m,
                p.lidar_range_max_m,
                p.force_gain_lon,
                p.force_gain_lat,
                p.force_gain_ver,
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
        p = self.params
        n = self.n_vehicles
        pos = np.asarray(vehicle_pos, dtype=float).reshape(n, 3)
        vel = np.asarray(vehicle_vel, dtype=float).reshape(n, 3)
        yaw = np.asarray(vehicle_yaw, dtype=float).reshape(n)
        payload = np.asarray(payload_pos, dtype=float).reshape(3)
        q = tasks.configuration(pos, yaw)
        relative = pos - pos.mean(axis=0)
        # h = mean - payload (III-B); h-dot from the velocities.
        h_rate = vel.mean(axis=0) - np.asarray(payload_vel, dtype=float).reshape(3)

        force = self._force_filter.update(np.asarray(cable_force_norm_n, dtype=float).reshape(n))
        rho = self.rho.at(t_s)
        self._ingest_scans(t_s, scans, yaw)
        held = self._force_hold.value(t_s)
        force_world, force_lateral_vertical, force_frontal = held[:, :3], held[:, 3:6], held[:, 6]

        # Path following (IV-C, eq. 8) and headings (IV-D).
        s = self._tracker.update(payload)
        ds = p.heading_rate_step_m
        points, tangents = self.path.position_and_tangent(np.array([s, s - ds, s + ds]))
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
            speed *= min(1.0, max(0.0, (self.path.length_m - s) / p.end_slowdown_distance_m))
        offset = avoidance.path_offset_from_world(
            force_lateral_vertical, p.path_offset_gain_m, p.path_offset_force_gain
        )
        reference = path_point + offset
        payload_demand = (
            objectives.path_velocity(speed, heading_ref, climb_ref)
            + self._path_gain * np.tanh(self._path_gain_2 * (reference - payload))
            + p.swing_rate_gain * h_rate
        )

        # Formation (IV-B) with flex (11) and load distribution (7). The desired relative
        # altitude of (7) moves with xi_r,z itself; its rate is taken as 0 (its error drives it).
        offsets, flexed = avoidance.formation_flex(
            self.formation.offsets_m(t_s), force_world, relative[:, :2], p.flex_gain_m
        )
        altitude = objectives.desired_relative_altitudes(
            relative[:, 2], force, rho, p.altitude_gain_m, p.force_gain_1_n
        )
        relative_ref = np.column_stack((offsets, altitude))
        relative_rate_ref = np.column_stack((self.formation.rates_m_s(t_s), np.zeros(n)))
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

        # Task 1 (15): only the pairs closer than d_min.
        distance = tasks.xy_distances(q, self._pairs)
        active = distance < p.distance_min_m
        active_pairs = self._pairs[active]
        distance_error = np.where(active, distance - p.distance_min_m, 0.0)
        if active_pairs.shape[0] == 0:
            v_c = v_task2.reshape(n, 4)  # J1 empty: its null space is everything (13)
        else:
            jacobian1 = tasks.distance_jacobian(q, active_pairs, p.coincident_distance_m)
            jacobian1_pinv = nullspace.pseudo_inverse(jacobian1, p.singular_value_min)
            v_task1 = nullspace.task1_velocity(jacobian1_pinv, p.distance_gain_1_s, distance_error[active])
            v_c = nullspace.compose(v_task1, jacobian1, jacobian1_pinv, v_task2).reshape(n, 4)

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
