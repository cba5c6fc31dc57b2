"""Numba kernel of the cables and payload (paper Section VI-B, Table I).

State (ENU world frame, z up, SI units): for n cables of M masses,
``mass_pos``/``mass_vel`` (n, M, 3) [m, m/s] and ``payload_pos``/``payload_vel`` (3,). Cable i is
the chain anchor_i -> mass (i, 0) -> ... -> mass (i, M-1) -> payload (M + 1 links); the anchors
(the joints under the helicopters, (n, 3) [m]) are moved from outside.

Forces on every point mass (Section VI-B):
- Kelvin-Voigt links: k (l - l0) along the link plus damping c (see ``damping_along_link``);
  links push as well as pull, like the NeHe rope's springs.
- gravity -m g z; air friction -c_air (v - wind) (or -c_air v, ``air_friction_relative_to_air``).
- drag (18) F = -0.5 rho cd A |v_rel| v_rel per link, v_rel = mean velocity of its two ends minus
  wind, A = d l0 (constant, footnote 3), shared half/half by its ends; on the payload with
  A = edge^2. The anchor's half of the first link's drag goes into the anchor force F_i (the
  helicopter does carry it).
- ground (NeHe rope), while below z_g: repulsion k_g (z_g - z) up, friction -c_f v_xy,
  absorption -c_a v_z only while v_z < 0. The payload touches with its bottom face
  (z - edge/2) and its constants are scaled by ``payload_ground_scale``.

Integration: the paper uses RK4 at 1 ms, which is unstable for this cable (highest mode ~3480
rad/s, paper-notes.md). ``advance`` uses velocity Verlet (kick-drift-kick, symplectic, stable
for omega h < 2) with ``n_substeps`` sub-steps per outer step; velocity-dependent forces at the
end of a sub-step are evaluated with the half-step velocity (one force evaluation per sub-step).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

if TYPE_CHECKING:
    from nsb_transport.cables.cable_params import CableKernelParams


@njit(cache=True, inline="always")
def _point_forces(
    pz: float,
    vx: float,
    vy: float,
    vz: float,
    wx: float,
    wy: float,
    wz: float,
    mass: float,
    ground_scale: float,
    bottom_offset: float,
    p: CableKernelParams,
) -> tuple[float, float, float]:
    """Gravity, air friction and ground force [N] on one point mass at height pz [m]."""
    c_air = p.air_friction_n_s_m
    air = p.air_friction_relative_to_air
    fx = -c_air * (vx - air * wx)
    fy = -c_air * (vy - air * wy)
    fz = -c_air * (vz - air * wz) - mass * p.gravity_m_s2
    penetration = p.ground_height_m - (pz - bottom_offset)
    if penetration > 0.0:
        fx -= ground_scale * p.ground_friction_n_s_m * vx
        fy -= ground_scale * p.ground_friction_n_s_m * vy
        if vz < 0.0:
            fz -= ground_scale * p.ground_absorption_n_s_m * vz
        fz += ground_scale * p.ground_repulsion_n_m * penetration
    return fx, fy, fz


@njit(cache=True, inline="always")
def _link_force(
    ax: float,
    ay: float,
    az: float,
    avx: float,
    avy: float,
    avz: float,
    bx: float,
    by: float,
    bz: float,
    bvx: float,
    bvy: float,
    bvz: float,
    wx: float,
    wy: float,
    wz: float,
    p: CableKernelParams,
) -> tuple[float, float, float, float, float, float]:
    """One link from end a to end b [m, m/s, ENU] in wind (wx, wy, wz) [m/s]: the
    spring-damper force on a (b gets its opposite) and the half of the link's drag (18) that
    each end gets [N]."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    dvx, dvy, dvz = bvx - avx, bvy - avy, bvz - avz
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    c = p.spring_damping_n_s_m
    fx = fy = fz = 0.0
    if length > 0.0:
        inv_length = 1.0 / length
        ux, uy, uz = dx * inv_length, dy * inv_length, dz * inv_length
        tension = p.spring_rate_n_m * (length - p.rest_length_m)
        if p.damping_along_link > 0.5:
            tension += c * (dvx * ux + dvy * uy + dvz * uz)
        fx, fy, fz = tension * ux, tension * uy, tension * uz
    if p.damping_along_link <= 0.5:
        fx += c * dvx
        fy += c * dvy
        fz += c * dvz
    # Drag (18) on the link as a cylinder, v_rel of its midpoint, half to each end.
    rx = 0.5 * (avx + bvx) - wx
    ry = 0.5 * (avy + bvy) - wy
    rz = 0.5 * (avz + bvz) - wz
    half_drag = 0.5 * p.link_drag_n_s2_m2 * math.sqrt(rx * rx + ry * ry + rz * rz)
    return fx, fy, fz, -half_drag * rx, -half_drag * ry, -half_drag * rz


@njit(cache=True)
def compute_forces(
    anchor_pos: np.ndarray,
    anchor_vel: np.ndarray,
    mass_pos: np.ndarray,
    mass_vel: np.ndarray,
    payload_pos: np.ndarray,
    payload_vel: np.ndarray,
    wind_enu: np.ndarray,
    p: CableKernelParams,
    mass_force_out: np.ndarray,
    payload_force_out: np.ndarray,
    anchor_force_out: np.ndarray,
) -> None:
    """Total force [N, ENU] on every point mass, on the payload, and of each first link on its
    anchor (the cable-force reading F_i), written into the three ``*_out`` arrays.

    anchor_pos/anchor_vel (n, 3) [m, m/s]; mass_pos/mass_vel (n, M, 3); payload_pos/payload_vel
    (3,); wind_enu (3,) [m/s]; mass_force_out (n, M, 3), payload_force_out (3,),
    anchor_force_out (n, 3).
    """
    n = mass_pos.shape[0]
    m_count = mass_pos.shape[1]
    wx, wy, wz = wind_enu[0], wind_enu[1], wind_enu[2]

    # Payload: gravity, air friction, ground at its bottom face, drag (18) on a cube face.
    fx, fy, fz = _point_forces(
        payload_pos[2],
        payload_vel[0],
        payload_vel[1],
        payload_vel[2],
        wx,
        wy,
        wz,
        p.payload_mass_kg,
        p.payload_ground_scale,
        p.payload_half_edge_m,
        p,
    )
    rx = payload_vel[0] - wx
    ry = payload_vel[1] - wy
    rz = payload_vel[2] - wz
    drag = p.payload_drag_n_s2_m2 * math.sqrt(rx * rx + ry * ry + rz * rz)
    payload_force_out[0] = fx - drag * rx
    payload_force_out[1] = fy - drag * ry
    payload_force_out[2] = fz - drag * rz

    for i in range(n):
        for j in range(m_count):
            fx, fy, fz = _point_forces(
                mass_pos[i, j, 2],
                mass_vel[i, j, 0],
                mass_vel[i, j, 1],
                mass_vel[i, j, 2],
                wx,
                wy,
                wz,
                p.link_mass_kg,
                1.0,
                0.0,
                p,
            )
            mass_force_out[i, j, 0] = fx
            mass_force_out[i, j, 1] = fy
            mass_force_out[i, j, 2] = fz
        # Link j joins point j-1 (the anchor for j = 0) to point j (the payload for j = M).
        fx, fy, fz, hx, hy, hz = _link_force(
            anchor_pos[i, 0], anchor_pos[i, 1], anchor_pos[i, 2],
            anchor_vel[i, 0], anchor_vel[i, 1], anchor_vel[i, 2],
            mass_pos[i, 0, 0], mass_pos[i, 0, 1], mass_pos[i, 0, 2],
            mass_vel[i, 0, 0], mass_vel[i, 0, 1], mass_vel[i, 0, 2],
            wx, wy, wz, p,
        )  # fmt: skip
        anchor_force_out[i, 0] = fx + hx
        anchor_force_out[i, 1] = fy + hy
        anchor_force_out[i, 2] = fz + hz
        mass_force_out[i, 0, 0] += hx - fx
        mass_force_out[i, 0, 1] += hy - fy
        mass_force_out[i, 0, 2] += hz - fz
        for j in range(1, m_count):
            fx, fy, fz, hx, hy, hz = _link_force(
                mass_pos[i, j - 1, 0], mass_pos[i, j - 1, 1], mass_pos[i, j - 1, 2],
                mass_vel[i, j - 1, 0], mass_vel[i, j - 1, 1], mass_vel[i, j - 1, 2],
                mass_pos[i, j, 0], mass_pos[i, j, 1], mass_pos[i, j, 2],
                mass_vel[i, j, 0], mass_vel[i, j, 1], mass_vel[i, j, 2],
                wx, wy, wz, p,
            )  # fmt: skip
            mass_force_out[i, j - 1, 0] += fx + hx
            mass_force_out[i, j - 1, 1] += fy + hy
            mass_force_out[i, j - 1, 2] += fz + hz
            mass_force_out[i, j, 0] += hx - fx
            mass_force_out[i, j, 1] += hy - fy
            mass_force_out[i, j, 2] += hz - fz
        last = m_count - 1
        fx, fy, fz, hx, hy, hz = _link_force(
            mass_pos[i, last, 0], mass_pos[i, last, 1], mass_pos[i, last, 2],
            mass_vel[i, last, 0], mass_vel[i, last, 1], mass_vel[i, last, 2],
            payload_pos[0], payload_pos[1], payload_pos[2],
            payload_vel[0], payload_vel[1], payload_vel[2],
            wx, wy, wz, p,
        )  # fmt: skip
        mass_force_out[i, last, 0] += fx + hx
        mass_force_out[i, last, 1] += fy + hy
        mass_force_out[i, last, 2] += fz + hz
        payload_force_out[0] += hx - fx
        payload_force_out[1] += hy - fy
        payload_force_out[2] += hz - fz


@njit(cache=True)
def _check_shapes(anchor_pos: np.ndarray, mass_pos: np.ndarray, p: CableKernelParams) -> None:
    if mass_pos.shape[1] != int(p.n_masses + 0.5):
        raise ValueError("mass_pos.shape[1] must equal the cable's n_masses")
    if anchor_pos.shape[0] != mass_pos.shape[0]:
        raise ValueError("anchor positions and mass_pos must have the same number of cables")


@njit(cache=True)
def first_link_forces(
    anchor_pos: np.ndarray,
    anchor_vel: np.ndarray,
    mass_pos: np.ndarray,
    mass_vel: np.ndarray,
    payload_pos: np.ndarray,
    payload_vel: np.ndarray,
    wind_enu: np.ndarray,
    p: CableKernelParams,
    anchor_force_out: np.ndarray,
) -> None:
    """Force [N, ENU] of each first link on its anchor now (F_i, no stepping), into
    anchor_force_out (n, 3). Arguments as in ``compute_forces``."""
    _check_shapes(anchor_pos, mass_pos, p)
    mass_force = np.empty_like(mass_pos)
    payload_force = np.empty(3)
    compute_forces(
        anchor_pos,
        anchor_vel,
        mass_pos,
        mass_vel,
        payload_pos,
        payload_vel,
        wind_enu,
        p,
        mass_force,
        payload_force,
        anchor_force_out,
    )


@njit(cache=True)
def advance(
    anchor_pos_start: np.ndarray,
    anchor_pos_end: np.ndarray,
    mass_pos: np.ndarray,
    mass_vel: np.ndarray,
    payload_pos: np.ndarray,
    payload_vel: np.ndarray,
    wind_enu: np.ndarray,
    p: CableKernelParams,
    dt: float,
    n_substeps: int,
    anchor_force_out: np.ndarray,
) -> None:
    """Advance cables and payload by dt [s] in place, with n_substeps velocity-Verlet sub-steps.

    The anchors (n, 3) [m, ENU] move linearly from anchor_pos_start to anchor_pos_end over dt
    (velocity (end - start) / dt). anchor_force_out (n, 3) [N, ENU] receives the mean over the
    step of the force the first link exerts on anchor i (F_i; points down under a hanging
    load). The mean is the trapezoidal one, so dt * F_i is exactly the impulse the integrator
    transmits through the anchor.
    """
    _check_shapes(anchor_pos_start, mass_pos, p)
    if n_substeps < 1 or not dt > 0.0:
        raise ValueError("advance needs dt > 0 and n_substeps >= 1")
    n = mass_pos.shape[0]
    m_count = mass_pos.shape[1]
    h = dt / n_substeps
    inv_m = 1.0 / p.link_mass_kg
    inv_mp = 1.0 / p.payload_mass_kg
    anchor_vel = (anchor_pos_end - anchor_pos_start) / dt
    anchor = anchor_pos_start.copy()
    mass_force = np.empty_like(mass_pos)
    payload_force = np.empty(3)
    anchor_force = np.empty((n, 3))

    compute_forces(
        anchor,
        anchor_vel,
        mass_pos,
        mass_vel,
        payload_pos,
        payload_vel,
        wind_enu,
        p,
        mass_force,
        payload_force,
        anchor_force,
    )
    for i in range(n):
        for a in range(3):
            anchor_force_out[i, a] = 0.5 * anchor_force[i, a]

    for s in range(n_substeps):
        # Kick (half step) and drift.
        for i in range(n):
            for j in range(m_count):
                for a in range(3):
                    mass_vel[i, j, a] += 0.5 * h * inv_m * mass_force[i, j, a]
                    mass_pos[i, j, a] += h * mass_vel[i, j, a]
        for a in range(3):
            payload_vel[a] += 0.5 * h * inv_mp * payload_force[a]
            payload_pos[a] += h * payload_vel[a]
        frac = (s + 1.0) / n_substeps
        for i in range(n):
            for a in range(3):
                anchor[i, a] = anchor_pos_start[i, a] + frac * (anchor_pos_end[i, a] - anchor_pos_start[i, a])
        compute_forces(
            anchor,
            anchor_vel,
            mass_pos,
            mass_vel,
            payload_pos,
            payload_vel,
            wind_enu,
            p,
            mass_force,
            payload_force,
            anchor_force,
        )
        # Second half kick with the new forces.
        for i in range(n):
            for j in range(m_count):
                for a in range(3):
                    mass_vel[i, j, a] += 0.5 * h * inv_m * mass_force[i, j, a]
        for a in range(3):
            payload_vel[a] += 0.5 * h * inv_mp * payload_force[a]
        weight = 0.5 if s == n_substeps - 1 else 1.0
        for i in range(n):
            for a in range(3):
                anchor_force_out[i, a] += weight * anchor_force[i, a]

    for i in range(n):
        for a in range(3):
            anchor_force_out[i, a] /= n_substeps


@njit(cache=True)
def energy(
    anchor_pos: np.ndarray,
    mass_pos: np.ndarray,
    mass_vel: np.ndarray,
    payload_pos: np.ndarray,
    payload_vel: np.ndarray,
    p: CableKernelParams,
) -> float:
    """Mechanical energy [J]: kinetic + link springs + gravity (z = 0 datum) + ground springs.

    anchor_pos (n, 3) [m], mass_pos/mass_vel (n, M, 3), payload_pos/payload_vel (3,).
    """
    n = mass_pos.shape[0]
    m_count = mass_pos.shape[1]
    g = p.gravity_m_s2
    k = p.spring_rate_n_m
    l0 = p.rest_length_m
    kg = p.ground_repulsion_n_m
    zg = p.ground_height_m
    mp = p.payload_mass_kg
    v2 = payload_vel[0] ** 2 + payload_vel[1] ** 2 + payload_vel[2] ** 2
    total = 0.5 * mp * v2 + mp * g * payload_pos[2]
    pen = zg - (payload_pos[2] - p.payload_half_edge_m)
    if pen > 0.0:
        total += 0.5 * kg * p.payload_ground_scale * pen * pen
    for i in range(n):
        for j in range(m_count):
            v2 = mass_vel[i, j, 0] ** 2 + mass_vel[i, j, 1] ** 2 + mass_vel[i, j, 2] ** 2
            total += 0.5 * p.link_mass_kg * v2 + p.link_mass_kg * g * mass_pos[i, j, 2]
            pen = zg - mass_pos[i, j, 2]
            if pen > 0.0:
                total += 0.5 * kg * pen * pen
        for j in range(m_count + 1):
            if j == 0:
                ax, ay, az = anchor_pos[i, 0], anchor_pos[i, 1], anchor_pos[i, 2]
            else:
                ax, ay, az = mass_pos[i, j - 1, 0], mass_pos[i, j - 1, 1], mass_pos[i, j - 1, 2]
            if j == m_count:
                bx, by, bz = payload_pos[0], payload_pos[1], payload_pos[2]
            else:
                bx, by, bz = mass_pos[i, j, 0], mass_pos[i, j, 1], mass_pos[i, j, 2]
            stretch = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2) - l0
            total += 0.5 * k * stretch * stretch
    return total
