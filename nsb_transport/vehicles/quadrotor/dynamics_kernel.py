"""Numba kernel of the X500 quadrotor: a rigid body with four rotors (Gazebo MulticopterMotorModel
forces, ``params`` names each value's origin) and the cable load at a joint below the c.g.

Frames as the X-Cell kernel (``vehicles/xcell60/dynamics_kernel.py``): NED navigation axes, FRD body axes
(x forward, y right, z down); the attitude is a scalar-first unit quaternion rotating body
vectors into NED (``nsb_transport.frames``). Rotors are numbered as in the SDF
(``params.ROTOR_SIGN_*``): 0 front right, 1 back left (both ccw seen from above), 2 front left,
3 back right (cw).

State vector (STATE_SIZE floats):
  I_POS         (3) c.g. position, NED [m]
  I_VEL         (3) u, v, w: c.g. velocity over ground in body axes [m/s]
  I_QUAT        (4) attitude quaternion body -> NED, scalar first [-]
  I_RATES       (3) p, q, r: body rates [rad/s]
  I_ROTOR_SPEED (4) rotor speeds w_0..w_3, magnitudes [rad/s]
Command vector (CMD_SIZE = 4): normalised motor commands u_0..u_3, saturated at [0, 1]; each
asks for the rotor speed idle + u (max - idle), reached with the first-order motor lag.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.vehicles.quadrotor.params import (
    ROTOR_COUNT,
    ROTOR_SIGN_X,
    ROTOR_SIGN_Y_FLU,
    ROTOR_TURNING_DIRECTION,
    QuadrotorKernel,
)
from nsb_transport.vehicles.rigid_body_kernel import (
    I_POS,
    I_QUAT,
    I_RATES,
    I_VEL,
    joint_position_at_ned,
    joint_velocity_at_ned,
    normalise_quaternion,
)

I_ROTOR_SPEED = 13
STATE_SIZE = 17

CMD_SIZE = ROTOR_COUNT

# Diagnostic outputs of ``outputs`` (N_OUTPUTS floats), body axes FRD.
O_ROTOR_THRUST_N = 0  # thrust of each rotor after the axial loss (4) [N]
O_ROTOR_FORCE_N = 4  # thrust + rotor drag of all rotors (3) [N]
O_ROTOR_MOMENT_N_M = 7  # moment of all rotor forces and torques about the c.g. (3) [N m]
O_ROTOR_DRAG_N = 10  # rotor drag of all rotors (3) [N]
O_BODY_DRAG_N = 13  # frame drag (3) [N]
O_AIRSPEED_BODY_M_S = 16  # u_a, v_a, w_a at the c.g. (3) [m/s]
O_LOAD_FORCE_BODY_N = 19  # cable force at the joint (3) [N]
O_LOAD_MOMENT_BODY_N_M = 22  # its moment about the c.g. (3) [N m]
O_ROTOR_SPEED_CMD_RAD_S = 25  # rotor speeds the saturated commands ask for (4) [rad/s]
N_OUTPUTS = 29

# Hub positions in FRD (y turns sign from the SDF's FLU); reaction torque about +z_FRD per
# thrust: +1 for a ccw rotor (it spins about -z_FRD, the body is pushed the other way).
_SIGN_X = np.array(ROTOR_SIGN_X)
_SIGN_Y_FRD = -np.array(ROTOR_SIGN_Y_FLU)
_YAW_SIGN_FRD = np.array(ROTOR_TURNING_DIRECTION)


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(cache=True)
def rotor_speed_demand(command: float, p: QuadrotorKernel) -> float:
    """Rotor speed [rad/s] a motor command (saturated at [0, 1]) asks for."""
    u = _clip(command, 0.0, 1.0)
    return p.idle_rotor_speed_rad_s + u * (p.max_rotor_speed_rad_s - p.idle_rotor_speed_rad_s)


@njit(cache=True)
def _rotation(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """Entries (row-major, 9 floats) of frames.quat_to_rotmat for the normalised quaternion."""
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    w, x, y, z = qw / n, qx / n, qy / n, qz / n
    return (
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )


@njit(cache=True)
def _evaluate(
    state: np.ndarray,
    cmd: np.ndarray,
    wind_ned: np.ndarray,
    load_force_ned: np.ndarray,
    p: QuadrotorKernel,
    dx: np.ndarray,
    out: np.ndarray,
    want_out: bool,
) -> None:
    """Fill dx (STATE_SIZE,) with the state derivative and, if want_out, out (N_OUTPUTS,)."""
    qw, qx, qy, qz = state[I_QUAT], state[I_QUAT + 1], state[I_QUAT + 2], state[I_QUAT + 3]
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = _rotation(qw, qx, qy, qz)
    u, v, w = state[I_VEL], state[I_VEL + 1], state[I_VEL + 2]
    pr, qr, rr = state[I_RATES], state[I_RATES + 1], state[I_RATES + 2]

    # Wind enters every aerodynamic term through the air-relative velocity (body axes).
    ua = u - (R00 * wind_ned[0] + R10 * wind_ned[1] + R20 * wind_ned[2])
    va = v - (R01 * wind_ned[0] + R11 * wind_ned[1] + R21 * wind_ned[2])
    wa = w - (R02 * wind_ned[0] + R12 * wind_ned[1] + R22 * wind_ned[2])
    # Cable load at the joint r = [0, 0, l] (as the X-Cell's paper 17): moment r x F.
    f_u = R00 * load_force_ned[0] + R10 * load_force_ned[1] + R20 * load_force_ned[2]
    f_v = R01 * load_force_ned[0] + R11 * load_force_ned[1] + R21 * load_force_ned[2]
    f_w = R02 * load_force_ned[0] + R12 * load_force_ned[1] + R22 * load_force_ned[2]
    L_l = -f_v * p.joint_offset_m
    M_l = f_u * p.joint_offset_m

    aero = p.aero_enabled > 0.5
    rotors = p.rotors_enabled > 0.5
    z = p.rotor_z_frd_m
    X = Y = Z = L = M = N = 0.0
    X_drag = Y_drag = 0.0
    for i in range(ROTOR_COUNT):
        x_i = _SIGN_X[i] * p.rotor_arm_x_m
        y_i = _SIGN_Y_FRD[i] * p.rotor_arm_y_m
        speed = state[I_ROTOR_SPEED + i]
        demand = rotor_speed_demand(cmd[i], p)
        if want_out:
            out[O_ROTOR_SPEED_CMD_RAD_S + i] = demand
        static_thrust = p.motor_constant_n_s2 * speed * speed
        thrust = 0.0
        if rotors:
            # First-order motor lag, faster speeding up than slowing down ([SDF]).
            tau = p.motor_time_constant_up_s if demand > speed else p.motor_time_constant_down_s
            dx[I_ROTOR_SPEED + i] = (demand - speed) / tau
            thrust = static_thrust
            # Reaction torque from the unscaled thrust, as Gazebo applies it.
            N += _YAW_SIGN_FRD[i] * p.moment_constant_m * static_thrust
        else:
            dx[I_ROTOR_SPEED + i] = 0.0
        fx = fy = 0.0
        if aero:
            # Air velocity of the hub: c.g. airspeed + omega x r_i.
            hx = ua + qr * z - rr * y_i
            hy = va + rr * x_i - pr * z
            hz = wa + pr * y_i - qr * x_i
            thrust *= _clip(1.0 - abs(hz) / p.axial_thrust_loss_speed_m_s, 0.0, 1.0)
            drag = abs(speed) * p.rotor_drag_coefficient_n_s2_m
            fx = -drag * hx
            fy = -drag * hy
            X_drag += fx
            Y_drag += fy
            roll = abs(speed) * p.rolling_moment_coefficient_n_s2
            L -= roll * hx
            M -= roll * hy
        fz = -thrust
        # r_i x (fx, fy, fz).
        L += y_i * fz - z * fy
        M += z * fx - x_i * fz
        N += x_i * fy - y_i * fx
        Z += fz
        if want_out:
            out[O_ROTOR_THRUST_N + i] = thrust
    X += X_drag
    Y += Y_drag

    X_body = Y_body = Z_body = 0.0
    if aero:
        airspeed = math.sqrt(ua * ua + va * va + wa * wa)
        q_half = 0.5 * p.air_density_kg_m3 * airspeed
        X_body = -q_half * p.drag_area_x_m2 * ua
        Y_body = -q_half * p.drag_area_y_m2 * va
        Z_body = -q_half * p.drag_area_z_m2 * wa

    # Rigid body (Newton-Euler in body axes, principal inertia), gravity from the attitude.
    g = p.gravity_m_s2
    m = p.mass_kg
    Ixx, Iyy, Izz = p.inertia_xx_kg_m2, p.inertia_yy_kg_m2, p.inertia_zz_kg_m2
    dx[I_VEL] = v * rr - w * qr + g * R20 + (X + X_body + f_u) / m
    dx[I_VEL + 1] = w * pr - u * rr + g * R21 + (Y + Y_body + f_v) / m
    dx[I_VEL + 2] = u * qr - v * pr + g * R22 + (Z + Z_body + f_w) / m
    dx[I_RATES] = qr * rr * (Iyy - Izz) / Ixx + (L + L_l) / Ixx
    dx[I_RATES + 1] = pr * rr * (Izz - Ixx) / Iyy + (M + M_l) / Iyy
    dx[I_RATES + 2] = pr * qr * (Ixx - Iyy) / Izz + N / Izz

    # Quaternion kinematics q_dot = 1/2 q (x) (0, p, q, r); NED position rate = R v.
    dx[I_QUAT] = 0.5 * (-qx * pr - qy * qr - qz * rr)
    dx[I_QUAT + 1] = 0.5 * (qw * pr + qy * rr - qz * qr)
    dx[I_QUAT + 2] = 0.5 * (qw * qr - qx * rr + qz * pr)
    dx[I_QUAT + 3] = 0.5 * (qw * rr + qx * qr - qy * pr)
    dx[I_POS] = R00 * u + R01 * v + R02 * w
    dx[I_POS + 1] = R10 * u + R11 * v + R12 * w
    dx[I_POS + 2] = R20 * u + R21 * v + R22 * w

    if want_out:
        out[O_ROTOR_FORCE_N] = X
        out[O_ROTOR_FORCE_N + 1] = Y
        out[O_ROTOR_FORCE_N + 2] = Z
        out[O_ROTOR_MOMENT_N_M] = L
        out[O_ROTOR_MOMENT_N_M + 1] = M
        out[O_ROTOR_MOMENT_N_M + 2] = N
        out[O_ROTOR_DRAG_N] = X_drag
        out[O_ROTOR_DRAG_N + 1] = Y_drag
        out[O_ROTOR_DRAG_N + 2] = 0.0
        out[O_BODY_DRAG_N] = X_body
        out[O_BODY_DRAG_N + 1] = Y_body
        out[O_BODY_DRAG_N + 2] = Z_body
        out[O_AIRSPEED_BODY_M_S] = ua
        out[O_AIRSPEED_BODY_M_S + 1] = va
        out[O_AIRSPEED_BODY_M_S + 2] = wa
        out[O_LOAD_FORCE_BODY_N] = f_u
        out[O_LOAD_FORCE_BODY_N + 1] = f_v
        out[O_LOAD_FORCE_BODY_N + 2] = f_w
        out[O_LOAD_MOMENT_BODY_N_M] = L_l
        out[O_LOAD_MOMENT_BODY_N_M + 1] = M_l
        out[O_LOAD_MOMENT_BODY_N_M + 2] = 0.0


@njit(cache=True)
def derivative(
    state: np.ndarray, cmd: np.ndarray, wind_ned: np.ndarray, load_force_ned: np.ndarray, p: QuadrotorKernel
) -> np.ndarray:
    """State derivative (STATE_SIZE,) for state (STATE_SIZE,), motor commands (4,) [-], wind_ned
    (3,) air velocity in NED [m/s] and load_force_ned (3,) force of the cable on the joint, NED
    [N]; p = QuadrotorParams.kernel()."""
    dx = np.empty(STATE_SIZE)
    _evaluate(state, cmd, wind_ned, load_force_ned, p, dx, dx, False)
    return dx


@njit(cache=True)
def outputs(
    state: np.ndarray, cmd: np.ndarray, wind_ned: np.ndarray, load_force_ned: np.ndarray, p: QuadrotorKernel
) -> np.ndarray:
    """Diagnostics (N_OUTPUTS,) at this state and input (indices O_*; units in their names)."""
    dx = np.empty(STATE_SIZE)
    out = np.empty(N_OUTPUTS)
    _evaluate(state, cmd, wind_ned, load_force_ned, p, dx, out, True)
    return out


@njit(cache=True)
def rk4_step(
    state: np.ndarray,
    cmd: np.ndarray,
    wind_ned: np.ndarray,
    load_force_ned: np.ndarray,
    p: QuadrotorKernel,
    dt: float,
) -> np.ndarray:
    """One classical RK4 step of dt [s] with the inputs held; the quaternion is renormalised."""
    n = STATE_SIZE
    k = np.empty((4, n))
    tmp = np.empty(n)
    _evaluate(state, cmd, wind_ned, load_force_ned, p, k[0], k[0], False)
    for i in range(n):
        tmp[i] = state[i] + 0.5 * dt * k[0, i]
    _evaluate(tmp, cmd, wind_ned, load_force_ned, p, k[1], k[1], False)
    for i in range(n):
        tmp[i] = state[i] + 0.5 * dt * k[1, i]
    _evaluate(tmp, cmd, wind_ned, load_force_ned, p, k[2], k[2], False)
    for i in range(n):
        tmp[i] = state[i] + dt * k[2, i]
    _evaluate(tmp, cmd, wind_ned, load_force_ned, p, k[3], k[3], False)
    new = np.empty(n)
    for i in range(n):
        new[i] = state[i] + dt / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    normalise_quaternion(new)
    return new


@njit(cache=True)
def joint_position_ned(state: np.ndarray, p: QuadrotorKernel) -> np.ndarray:
    """Position (3,) of the cable joint, joint_offset_m below the c.g. on the body z axis, NED [m]."""
    return joint_position_at_ned(state, p.joint_offset_m)


@njit(cache=True)
def joint_velocity_ned(state: np.ndarray, p: QuadrotorKernel) -> np.ndarray:
    """Velocity (3,) of the cable joint, NED [m/s]: R (v + omega x [0, 0, l])."""
    return joint_velocity_at_ned(state, p.joint_offset_m)
