"""The coupled physics step of the testbed: n helicopters (RK4) and the cable/payload system
(sub-stepped, stable), exchanging the joint positions and the cable-force readings F_i.

Coupling per outer step of ``dt`` (paper VI-C: RK4 at 1 ms): each helicopter advances by RK4
holding the load force of the previous step constant; the cables then advance with their anchors
moving linearly from the old to the new joint positions, and the mean first-link force over the
sub-steps becomes the load of the next helicopter step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.cables import cable_kernel as ck
from nsb_transport.control import xcell_adaptation_kernel as ak
from nsb_transport.frames import (
    enu_to_ned,
    ned_to_enu,
    quat_ned_frd_to_enu_flu,
    quat_to_euler,
    quat_to_rotmat,
    yaw_ned_to_enu,
)
from nsb_transport.vehicles import xcell60_kernel as xk

# Health codes returned by ``advance`` (0 = healthy); the vehicle index is returned beside them.
HEALTH_OK = 0
HEALTH_VEHICLE_NOT_FINITE = 1
HEALTH_VEHICLE_SPEED = 2
HEALTH_VEHICLE_RATE = 3
HEALTH_ROTOR_SPEED = 4
HEALTH_CABLE_NOT_FINITE = 5
HEALTH_CABLE_STRETCH = 6
HEALTH_PAYLOAD_NOT_FINITE = 7
HEALTH_VEHICLE_GROUND = 8


@njit(cache=True)
def vehicle_health(state: np.ndarray, limits: np.ndarray) -> int:
    """Health code of one helicopter state; limits = [max speed m/s, max rate rad/s,
    min rotor speed rad/s, max rotor speed rad/s, max link stretch ratio, ground height m (ENU)]."""
    for k in range(state.shape[0]):
        if not math.isfinite(state[k]):
            return HEALTH_VEHICLE_NOT_FINITE
    if -state[xk.I_POS + 2] < limits[5]:  # NED down -> ENU height of the c.g.
        return HEALTH_VEHICLE_GROUND
    u, v, w = state[xk.I_VEL], state[xk.I_VEL + 1], state[xk.I_VEL + 2]
    if u * u + v * v + w * w > limits[0] * limits[0]:
        return HEALTH_VEHICLE_SPEED
    p, q, r = state[xk.I_RATES], state[xk.I_RATES + 1], state[xk.I_RATES + 2]
    if p * p + q * q + r * r > limits[1] * limits[1]:
        return HEALTH_VEHICLE_RATE
    omega = state[xk.I_OMEGA]
    if omega < limits[2] or omega > limits[3]:
        return HEALTH_ROTOR_SPEED
    return HEALTH_OK


@njit(cache=True)
def cable_health(
    anchor_pos: np.ndarray,
    mass_pos: np.ndarray,
    payload_pos: np.ndarray,
    rest_length_m: float,
    max_stretch_ratio: float,
) -> tuple[int, int]:
    """(health code, cable index) of the cable/payload state."""
    max_len2 = (max_stretch_ratio * rest_length_m) ** 2
    n_cables, n_masses = mass_pos.shape[0], mass_pos.shape[1]
    # Fast pass: `not d2 <= max` is also true for NaN and inf, so one comparison per link finds
    # every unhealthy cable; only then is the cause sorted out.
    healthy = True
    for c in range(n_cables):
        ax, ay, az = anchor_pos[c, 0], anchor_pos[c, 1], anchor_pos[c, 2]
        for m in range(n_masses + 1):
            if m < n_masses:
                bx, by, bz = mass_pos[c, m, 0], mass_pos[c, m, 1], mass_pos[c, m, 2]
            else:
                bx, by, bz = payload_pos[0], payload_pos[1], payload_pos[2]
            d2 = (bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2
            if not d2 <= max_len2:
                healthy = False
            ax, ay, az = bx, by, bz
    if healthy:
        return HEALTH_OK, -1
    return _cable_health_cause(anchor_pos, mass_pos, payload_pos, max_len2)


@njit(cache=True)
def _cable_health_cause(
    anchor_pos: np.ndarray, mass_pos: np.ndarray, payload_pos: np.ndarray, max_len2: float
) -> tuple[int, int]:
    """The first cause, in order payload, then each cable's links: a non-finite value or a link
    longer than sqrt(max_len2) [m]."""
    for a in range(3):
        if not math.isfinite(payload_pos[a]):
            return HEALTH_PAYLOAD_NOT_FINITE, -1
    n_cables, n_masses = mass_pos.shape[0], mass_pos.shape[1]
    for c in range(n_cables):
        prev = anchor_pos[c]
        for m in range(n_masses + 1):
            nxt = mass_pos[c, m] if m < n_masses else payload_pos
            d2 = 0.0
            for a in range(3):
                if not math.isfinite(nxt[a]):
                    return HEALTH_CABLE_NOT_FINITE, c
                d2 += (nxt[a] - prev[a]) ** 2
            if d2 > max_len2:
                return HEALTH_CABLE_STRETCH, c
            prev = nxt
    return HEALTH_OK, -1


@njit(cache=True)
def advance(
    heli_states: np.ndarray,
    cmds: np.ndarray,
    winds_enu: np.ndarray,
    load_force_enu: np.ndarray,
    mass_pos: np.ndarray,
    mass_vel: np.ndarray,
    payload_pos: np.ndarray,
    payload_vel: np.ndarray,
    heli_p,
    cable_p,
    dt: float,
    n_substeps: int,
    limits: np.ndarray,
    rest_length_m: float,
) -> tuple[int, int, int]:
    """Advance the whole testbed by ``winds_enu.shape[0]`` steps of ``dt`` [s], in place.

    heli_states (n, STATE_SIZE) model states; cmds (n, 5) servo commands held over the call;
    winds_enu (k, 3) air velocity for each step [m/s]; load_force_enu (n, 3) cable-force readings
    F_i [N, ENU], read as the load of the first step and overwritten with the newest readings.
    With mass_pos of zero masses per cable there is no cable stage. Returns (health code, index,
    steps done).
    """
    n = heli_states.shape[0]
    anchor_start = np.empty((n, 3))
    anchor_end = np.empty((n, 3))
    for i in range(n):
        anchor_start[i] = ned_to_enu(xk.joint_position_ned(heli_states[i], heli_p))
    for k in range(winds_enu.shape[0]):
        wind_ned = enu_to_ned(winds_enu[k])
        for i in range(n):
            heli_states[i] = xk.rk4_step(
                heli_states[i], cmds[i], wind_ned, enu_to_ned(load_force_enu[i]), heli_p, dt
            )
            code = vehicle_health(heli_states[i], limits)
            if code != HEALTH_OK:
                return code, i, k
            anchor_end[i] = ned_to_enu(xk.joint_position_ned(heli_states[i], heli_p))
        if mass_pos.shape[1] > 0:
            ck.advance(
                anchor_start,
                anchor_end,
                mass_pos,
                mass_vel,
                payload_pos,
                payload_vel,
                winds_enu[k],
                cable_p,
                dt,
                n_substeps,
                load_force_enu,
            )
            code, c = cable_health(anchor_end, mass_pos, payload_pos, rest_length_m, limits[4])
            if code != HEALTH_OK:
                return code, c, k
        anchor_start[:] = anchor_end  # this step's end is the next step's start
    return HEALTH_OK, -1, winds_enu.shape[0]


# Columns of ``observe``'s output.
OBS_POS = 0  # c.g. position (3) [m, ENU]
OBS_VEL = 3  # c.g. velocity (3) [m/s, ENU]
OBS_EULER_NED = 6  # roll, pitch, yaw (3) [rad] of the FRD body in NED
OBS_YAW_ENU = 9  # heading from +x, counter-clockwise [rad]
OBS_RATES_FLU = 10  # body rates (3) [rad/s] in FLU axes
OBS_ROTOR = 13  # main-rotor speed [rad/s]
OBS_QUAT_ENU = 14  # attitude (4), scalar-first quaternion FLU body -> ENU
OBS_JOINT_ENU = 18  # position (3) [m, ENU] of the cable joint under the c.g.
OBS_SIZE = 21


@njit(cache=True)
def observe_one(state: np.ndarray, out: np.ndarray) -> None:
    """World-frame observation of one helicopter state: the columns before OBS_QUAT_ENU (what
    the adaptation stage reads)."""
    q = state[xk.I_QUAT : xk.I_QUAT + 4]
    out[OBS_POS : OBS_POS + 3] = ned_to_enu(state[xk.I_POS : xk.I_POS + 3])
    out[OBS_VEL : OBS_VEL + 3] = ned_to_enu(quat_to_rotmat(q) @ state[xk.I_VEL : xk.I_VEL + 3])
    euler = quat_to_euler(q)
    out[OBS_EULER_NED : OBS_EULER_NED + 3] = euler
    out[OBS_YAW_ENU] = yaw_ned_to_enu(euler[2])
    out[OBS_RATES_FLU] = state[xk.I_RATES]
    out[OBS_RATES_FLU + 1] = -state[xk.I_RATES + 1]
    out[OBS_RATES_FLU + 2] = -state[xk.I_RATES + 2]
    out[OBS_ROTOR] = state[xk.I_OMEGA]


@njit(cache=True)
def observe(heli_states: np.ndarray, out: np.ndarray, joint_offset_m: float) -> None:
    """World-frame observations (n, OBS_SIZE) of the helicopter states, in one pass; the cable
    joints sit ``joint_offset_m`` [m] below the c.g. on the body z axis (``XCellKernel``'s; the
    parameter set itself is not passed: unboxing its 71 fields costs ~10 us a call)."""
    for i in range(heli_states.shape[0]):
        state = heli_states[i]
        observe_one(state, out[i])
        out[i, OBS_QUAT_ENU : OBS_QUAT_ENU + 4] = quat_ned_frd_to_enu_flu(state[xk.I_QUAT : xk.I_QUAT + 4])
        out[i, OBS_JOINT_ENU : OBS_JOINT_ENU + 3] = ned_to_enu(
            xk.joint_position_at_ned(state, joint_offset_m)
        )


@njit(cache=True)
def advance_adapted(
    heli_states: np.ndarray,
    v_c: np.ndarray,
    adapt_memory: np.ndarray,
    adapt_constants: np.ndarray,
    steps_per_tick: int,
    winds_enu: np.ndarray,
    load_force_enu: np.ndarray,
    mass_pos: np.ndarray,
    mass_vel: np.ndarray,
    payload_pos: np.ndarray,
    payload_vel: np.ndarray,
    heli_p,
    cable_p,
    dt: float,
    n_substeps: int,
    limits: np.ndarray,
    rest_length_m: float,
    cmds: np.ndarray,
) -> tuple[int, int, int]:
    """Adaptation stage and physics together: every ``steps_per_tick`` physics steps each
    vehicle's X-Cell adaptation (``xcell_adaptation_kernel.update``) turns v_c (n, 4), held over
    the call, and its observed state into servo commands ``cmds`` (n, 5) (left at the last ones),
    then ``advance`` steps the physics. ``winds_enu`` has one row per physics step (a whole
    number of ticks). Returns (health code, index, physics steps done)."""
    n = heli_states.shape[0]
    obs = np.empty(OBS_SIZE)
    tick_dt = steps_per_tick * dt
    n_ticks = winds_enu.shape[0] // steps_per_tick
    done = 0
    for k in range(n_ticks):
        for i in range(n):
            observe_one(heli_states[i], obs)
            cmds[i] = ak.update(
                v_c[i],
                obs[OBS_VEL : OBS_VEL + 3],
                obs[OBS_EULER_NED],
                -obs[OBS_EULER_NED + 1],  # FRD pitch -> FLU pitch (nose down > 0)
                obs[OBS_YAW_ENU],
                obs[OBS_RATES_FLU : OBS_RATES_FLU + 3],
                adapt_memory[i],
                adapt_constants[i],
                tick_dt,
            )
        code, index, steps = advance(
            heli_states, cmds, winds_enu[k * steps_per_tick : (k + 1) * steps_per_tick], load_force_enu,
            mass_pos, mass_vel, payload_pos, payload_vel, heli_p, cable_p, dt, n_substeps, limits,
            rest_length_m,
        )  # fmt: skip
        done += steps
        if code != HEALTH_OK:
            return code, index, done
    return HEALTH_OK, -1, done
