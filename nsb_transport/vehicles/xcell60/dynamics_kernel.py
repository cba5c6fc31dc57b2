"""Numba kernel of the Gavrilets X-Cell .60 nonlinear helicopter model ([H], ch. 15) with the
seed paper's cable load (paper Eqs. 16-17).

Frames: NED navigation axes, FRD body axes (x forward, y right, z down); the attitude is a
scalar-first unit quaternion rotating body vectors into NED (``nsb_transport.frames``).
Print errors "[H] 4.x" and sections "ref x.y" refer to ``/work/shared/reference/xcell60-model.md``.

State vector (STATE_SIZE floats):
  I_POS   (3) c.g. position, NED [m]
  I_VEL   (3) u, v, w: c.g. velocity over ground in body axes [m/s]
  I_QUAT  (4) attitude quaternion body -> NED, scalar first [-]
  I_RATES (3) p, q, r: body rates [rad/s]
  I_A1, I_B1  longitudinal / lateral tip-path-plane flap [rad] (a1 > 0 aft, b1 > 0 right)
  I_OMEGA     main-rotor speed relative to the airframe [rad/s]
  I_GOV       governor integral omega_i [rad]
  I_SERVO_COL, I_SERVO_LON, I_SERVO_LAT (3 each): [x, dx/dt, surface] of the third-order servo
      (second order x, then the lead-lag network; the surface deflection is the output) [rad,
      rad/s, rad]
  I_SERVO_TAIL (2): [x, dx/dt] of the second-order tail servo; x is the tail pitch command
      delta_r^cmd the blades see [rad, rad/s]
Command vector (CMD_SIZE = 5): [collective theta0 rad, longitudinal cyclic rad, lateral cyclic
rad, tail-rotor pitch command delta_r^cmd rad, governor set-point Omega_c rad/s (governor on)
or throttle delta_t in [0, 1] (governor off)], saturated at the ranges of [H] 15.5 (ref 6).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.vehicles.rigid_body_kernel import (
    I_POS,
    I_QUAT,
    I_RATES,
    I_VEL,
    joint_position_at_ned,
    joint_velocity_at_ned,
    normalise_quaternion,
)
from nsb_transport.vehicles.xcell60.params import XCellKernel

I_A1 = 13
I_B1 = 14
I_OMEGA = 15
I_GOV = 16
I_SERVO_COL = 17
I_SERVO_LON = 20
I_SERVO_LAT = 23
I_SERVO_TAIL = 26
STATE_SIZE = 28
# Offsets inside a servo block.
SERVO_POS = 0
SERVO_RATE = 1
SERVO_OUT = 2

C_COLLECTIVE = 0
C_LON_CYCLIC = 1
C_LAT_CYCLIC = 2
C_TAIL_PITCH = 3
C_ROTOR = 4
CMD_SIZE = 5

# Diagnostic outputs of ``outputs`` (N_OUTPUTS floats).
O_THRUST_N = 0  # main-rotor thrust T_mr [N] (along -z of the tip-path plane)
O_ROTOR_TORQUE_N_M = 1  # main-rotor aerodynamic torque Q_mr [N m]
O_ROTOR_POWER_W = 2  # P_mr = Q_mr Omega [W]
O_INDUCED_VELOCITY_M_S = 3  # V_imr = lambda0 Omega R [m/s], positive down
O_LAMBDA0 = 4  # induced inflow ratio [-]
O_MU = 5  # advance ratio [-]
O_MU_Z = 6  # normal inflow ratio w_a / (Omega R) [-]
O_THRUST_COEFF = 7  # C_T after the C_T,max clip [-]
O_THROTTLE = 8  # throttle delta_t [-]
O_ENGINE_POWER_W = 9  # P_e [W]
O_ENGINE_TORQUE_N_M = 10  # Q_e (main-rotor shaft) [N m]
O_TAIL_FORCE_N = 11  # Y_tr (body y) [N]
O_TAIL_TORQUE_N_M = 12  # Q_tr (tail shaft) [N m]
O_TAIL_POWER_W = 13  # Q_tr Omega_tr [W]
O_TAIL_INDUCED_VELOCITY_M_S = 14  # V_itr (positive toward +y) [m/s]
O_WAKE_FACTOR = 15  # K_lambda [-]
O_FIN_FORCE_N = 16  # Y_vf [N]
O_STAB_FORCE_N = 17  # Z_ht [N]
O_STAB_PITCH_MOMENT_N_M = 18  # M_ht [N m]
O_FUS_FORCE_N = 19  # X_fus, Y_fus, Z_fus (3) [N]
O_AIRSPEED_BODY_M_S = 22  # u_a, v_a, w_a (3) [m/s]
O_LOAD_FORCE_BODY_N = 25  # F_u, F_v, F_w (3) [N]
O_LOAD_MOMENT_BODY_N_M = 28  # L_l, M_l, N_l (3) [N m]
O_MR_MOMENT_N_M = 31  # L_mr, M_mr (2) [N m]
O_TAIL_ROLL_YAW_N_M = 33  # L_tr, N_tr (2) [N m]
O_FIN_ROLL_YAW_N_M = 35  # L_vf, N_vf (2) [N m]
O_FLAP_TIME_CONSTANT_S = 37  # tau_e [s]
O_INFLOW_ITERATIONS = 38  # Newton iterations used (bisection fallback adds to it)
O_ENGINE_SPEED_RAD_S = 39  # n_es Omega [rad/s]
O_SURFACES = 40  # collective, lon cyclic, lat cyclic, total tail pitch delta_r (4) [rad]
N_OUTPUTS = 44

# Tail-rotor derivative curves digitised from [H] Figs. 15.8/15.9 (ref 1.4), computed by the
# author for the 8.2 kg aircraft at nominal rotor speed, versus the equivalent speed
# |mu_tr| * (nominal tail tip speed). Both are negative (the PDF loses the signs: [H] 4.16).
TAIL_CURVE_SPEED_M_S = np.array([0.0, 1.0, 2.0, 3.0, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0, 25.0])
TAIL_CURVE_Y_V_PER_S = np.array(
    [-0.0415, -0.042, -0.044, -0.047, -0.048, -0.053, -0.060, -0.066, -0.072, -0.077, -0.080, -0.086]
)
TAIL_CURVE_Y_DR_M_S2_RAD = np.array(
    [-5.15, -5.09, -5.00, -4.87, -4.80, -4.73, -4.80, -5.00, -5.25, -5.52, -5.80, -6.35]
)
TAIL_CURVE_MASS_KG = 8.2

_BISECTION_ITERATIONS = 80


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(cache=True)
def _interp(x: float, xs: np.ndarray, ys: np.ndarray) -> float:
    """Piecewise-linear interpolation, held constant outside the table."""
    n = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    k = 1
    while xs[k] < x:
        k += 1
    t = (x - xs[k - 1]) / (xs[k] - xs[k - 1])
    return ys[k - 1] + t * (ys[k] - ys[k - 1])


@njit(cache=True)
def _inflow_residual(lam: float, c_pitch: float, mu: float, mu_z: float, a_sigma: float, eta: float) -> float:
    """g(lambda) = 2 eta lambda sqrt(mu^2 + (lambda - mu_z)^2) - C_T(lambda) (Eqs. 15.3-15.5)."""
    ct = 0.5 * a_sigma * (c_pitch + 0.5 * (mu_z - lam))
    return 2.0 * eta * lam * math.sqrt(mu * mu + (lam - mu_z) ** 2) - ct


@njit(cache=True)
def inflow(theta0_rad: float, mu: float, mu_z: float, p: XCellKernel) -> tuple[float, float, int]:
    """Main-rotor induced inflow ratio lambda0 [-], ideal thrust coefficient C_T [-] and the
    iterations used, for collective theta0 [rad], advance ratio mu >= 0 and normal inflow ratio
    mu_z (positive descending) (Eqs. 15.3-15.6).

    The source's damped Newton iteration (factor f_j, Padfield) runs to ``inflow_tolerance`` or
    ``inflow_max_iterations``; its denominator is kept away from zero. Where it does not converge
    (axial flight near C_T = 0, the vortex-ring corner that momentum theory cannot represent) a
    bisection on the momentum equation, which always has a root, finishes the job.
    """
    a_sigma = p.main_rotor_lift_slope_per_rad * p.sigma_mr
    eta = p.wake_contraction
    mu2 = mu * mu
    c_pitch = theta0_rad * (1.0 / 3.0 + 0.5 * mu2)
    # Start from the axial momentum value of the thrust at lambda0 = mu_z (never at the
    # singular point lambda0 = mu_z itself).
    ct0 = 0.5 * a_sigma * c_pitch
    lam = mu_z + math.copysign(max(math.sqrt(abs(ct0) / (2.0 * eta)), 1e-3), ct0)
    tol = p.inflow_tolerance
    max_it = int(p.inflow_max_iterations)
    converged = False
    it = 0
    while it < max_it:
        it += 1
        ct = 0.5 * a_sigma * (c_pitch + 0.5 * (mu_z - lam))
        lam_sq = mu2 + (lam - mu_z) ** 2
        root = math.sqrt(lam_sq)
        # Eq. 15.6 step h, denominator guarded (it vanishes in the vortex-ring state).
        den = 2.0 * eta * lam_sq * root + 0.25 * a_sigma * lam_sq - ct * (mu_z - lam)
        if abs(den) < 1e-14:
            den = math.copysign(1e-14, den)
        step = -(2.0 * eta * lam * root - ct) * lam_sq / den
        # Damped (f_j) far from the root as the source does; full Newton steps once close,
        # where they converge quadratically to the same root (21 -> ~6 iterations in hover).
        if abs(step) > p.inflow_full_newton_below:
            step *= p.inflow_newton_damping
        lam += step
        if abs(step) < tol:
            converged = True
            break
    if not converged or not math.isfinite(lam):
        lo = min(mu_z, 0.0) - 1.0
        hi = max(mu_z, 0.0) + 1.0
        for _ in range(_BISECTION_ITERATIONS):
            it += 1
            mid = 0.5 * (lo + hi)
            if _inflow_residual(mid, c_pitch, mu, mu_z, a_sigma, eta) > 0.0:
                hi = mid
            else:
                lo = mid
            if hi - lo < tol:
                break
        lam = 0.5 * (lo + hi)
    ct = 0.5 * a_sigma * (c_pitch + 0.5 * (mu_z - lam))
    return lam, ct, it


@njit(cache=True)
def _saturated(cmd: np.ndarray, p: XCellKernel) -> tuple[float, float, float, float, float]:
    """Commands saturated at the input ranges of [H] 15.5 (ref 6), as five floats."""
    col = _clip(cmd[C_COLLECTIVE], -p.collective_limit_rad, p.collective_limit_rad)
    lon = _clip(cmd[C_LON_CYCLIC], -p.cyclic_limit_rad, p.cyclic_limit_rad)
    lat = _clip(cmd[C_LAT_CYCLIC], -p.cyclic_limit_rad, p.cyclic_limit_rad)
    tail = _clip(cmd[C_TAIL_PITCH], -p.tail_pitch_cmd_limit_rad, p.tail_pitch_cmd_limit_rad)
    governed = p.governor_enabled > 0.5
    rotor = max(cmd[C_ROTOR], 0.0) if governed else _clip(cmd[C_ROTOR], 0.0, 1.0)
    return col, lon, lat, tail, rotor


@njit(cache=True)
def saturate_command(cmd: np.ndarray, p: XCellKernel) -> np.ndarray:
    """Commands (5,) saturated at the input ranges of [H] 15.5 (ref 6): collective +-0.183 rad,
    cyclic +-0.096 rad, tail pitch command +-0.38 rad, throttle [0, 1] (governor off) or a
    non-negative rotor-speed set-point [rad/s] (governor on; [H] gives no range)."""
    out = np.empty(CMD_SIZE)
    out[0], out[1], out[2], out[3], out[4] = _saturated(cmd, p)
    return out


@njit(cache=True)
def _rotation(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """Entries (row-major, 9 floats) of frames.quat_to_rotmat for the normalised quaternion,
    without allocating (the derivative is the hot path)."""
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
def _servo3(state: np.ndarray, dx: np.ndarray, i: int, u: float, p: XCellKernel) -> float:
    """Collective/cyclic servo ([H] 15.5): omega_n^2/(s^2 + 2 zeta omega_n s + omega_n^2) then
    the lag network (s/T_z + 1)/(s/T_p + 1), T_z, T_p in rad/s ([H] 4.7). Returns the surface."""
    if p.servo_dynamics_enabled < 0.5:
        dx[i] = 0.0
        dx[i + 1] = 0.0
        dx[i + 2] = 0.0
        return u
    x, xd, z = state[i], state[i + 1], state[i + 2]
    wn = p.servo_natural_freq_rad_s
    dx[i] = xd
    dx[i + 1] = wn * wn * (u - x) - 2.0 * p.servo_damping * wn * xd
    dx[i + 2] = p.servo_pole_rad_s * (x - z) + (p.servo_pole_rad_s / p.servo_zero_rad_s) * xd
    return z


@njit(cache=True)
def _evaluate(
    state: np.ndarray,
    cmd: np.ndarray,
    wind_ned: np.ndarray,
    load_force_ned: np.ndarray,
    p: XCellKernel,
    dx: np.ndarray,
    out: np.ndarray,
    want_out: bool,
) -> None:
    """Fill dx (STATE_SIZE,) with the state derivative and, if want_out, out (N_OUTPUTS,)."""
    c_col, c_lon, c_lat, c_tail, c_rotor = _saturated(cmd, p)

    # Servos ([H] 15.5): surface deflections seen by the rotors.
    col = _servo3(state, dx, I_SERVO_COL, c_col, p)
    lon = _servo3(state, dx, I_SERVO_LON, c_lon, p)
    lat = _servo3(state, dx, I_SERVO_LAT, c_lat, p)
    if p.servo_dynamics_enabled > 0.5:
        wn = p.tail_servo_natural_freq_rad_s
        x, xd = state[I_SERVO_TAIL], state[I_SERVO_TAIL + 1]
        dx[I_SERVO_TAIL] = xd
        dx[I_SERVO_TAIL + 1] = wn * wn * (c_tail - x) - 2.0 * p.tail_servo_damping * wn * xd
        tail_cmd = x
    else:
        dx[I_SERVO_TAIL] = 0.0
        dx[I_SERVO_TAIL + 1] = 0.0
        tail_cmd = c_tail

    # Kinematics.
    qw, qx, qy, qz = state[I_QUAT], state[I_QUAT + 1], state[I_QUAT + 2], state[I_QUAT + 3]
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = _rotation(qw, qx, qy, qz)
    u, v, w = state[I_VEL], state[I_VEL + 1], state[I_VEL + 2]
    pr, qr, rr = state[I_RATES], state[I_RATES + 1], state[I_RATES + 2]

    # Wind enters every component through the air-relative velocity (body axes, ref 2).
    ua = u - (R00 * wind_ned[0] + R10 * wind_ned[1] + R20 * wind_ned[2])
    va = v - (R01 * wind_ned[0] + R11 * wind_ned[1] + R21 * wind_ned[2])
    wa = w - (R02 * wind_ned[0] + R12 * wind_ned[1] + R22 * wind_ned[2])
    # Cable load at the joint, in body axes (paper 17).
    f_u = R00 * load_force_ned[0] + R10 * load_force_ned[1] + R20 * load_force_ned[2]
    f_v = R01 * load_force_ned[0] + R11 * load_force_ned[1] + R21 * load_force_ned[2]
    f_w = R02 * load_force_ned[0] + R12 * load_force_ned[1] + R22 * load_force_ned[2]
    # Paper (17): torques of the joint force at r = [0, 0, l_l] (N_l = 0).
    L_l = -f_v * p.joint_offset_m
    M_l = f_u * p.joint_offset_m

    rho = p.air_density_kg_m3
    X_mr = Y_mr = Z_mr = L_mr = M_mr = 0.0
    X_fus = Y_fus = Z_fus = 0.0
    Y_tr = L_tr = N_tr = Y_vf = L_vf = N_vf = Z_ht = M_ht = 0.0
    Q_e = Q_mr = Q_tr = T_mr = P_e = throttle = 0.0
    lambda0 = ct = mu = mu_z = V_imr = V_itr = K_lam = tau_e = 0.0
    n_inflow = 0
    omega_state = state[I_OMEGA]
    omega = max(omega_state, p.rotor_speed_floor_rad_s)
    if p.aero_enabled > 0.5:
        # 3.1 Main-rotor thrust with the iterative inflow (Eqs. 15.3-15.7).
        tip = omega * p.main_rotor_radius_m
        mu = math.sqrt(ua * ua + va * va) / tip
        mu_z = wa / tip
        lambda0, ct, n_inflow = inflow(col, mu, mu_z, p)
        # [H] 4.8: C_T,max from Table 15.1 (0.0055), not the text's 2.5 m g (0.0052 here).
        ct = _clip(ct, -p.main_rotor_ct_max, p.main_rotor_ct_max)
        dyn_mr = rho * tip * tip * p.disc_area_mr_m2
        T_mr = ct * dyn_mr
        # [H] 4.9: V_imr = lambda0 Omega R everywhere (4.2 vs 4.5 m/s in hover is just Eq. 15.2
        # without / with the wake factor eta_w).
        V_imr = lambda0 * tip
        # 3.2 Torque (Eqs. 15.11-15.12).
        cq = ct * (lambda0 - mu_z) + p.main_rotor_profile_drag * p.sigma_mr / 8.0 * (
            1.0 + 7.0 / 3.0 * mu * mu
        )
        Q_mr = cq * dyn_mr * p.main_rotor_radius_m

        # 3.3 Lumped rotor + flybar flapping (Eqs. 15.17-15.18, 15.23, 15.25-15.27).
        # [H] 4.12: tau_e = 16/(gamma_fb Omega) as in Eq. 15.23 (the text's 0.1 s / 0.144 s are
        # rounded or inconsistent quotes).
        tau_e = 16.0 / (p.flybar_lock_number * omega)
        speed_sq = (omega / p.nominal_rotor_speed_rad_s) ** 2
        B_lat = p.lat_cyclic_flap_gain * speed_sq
        A_lon = p.lon_cyclic_flap_gain * speed_sq
        da1_dmu = 2.0 * p.flap_speed_scaling * (4.0 / 3.0 * col - lambda0)
        a_sigma = p.main_rotor_lift_slope_per_rad * p.sigma_mr
        # [H] 4.6: Eq. 15.27's "sign(mu)" read as sign(u_a) (mu >= 0), for backward flight.
        # [H] 4.14: this term belongs to the a1 equation (15.18), not 15.17.
        da1_dmuz = (
            p.flap_speed_scaling
            * 16.0
            * mu
            * mu
            / ((1.0 - 0.5 * mu * mu) * (8.0 * mu + a_sigma))
            * math.copysign(1.0, ua)
        )
        a1, b1 = state[I_A1], state[I_B1]
        dx[I_A1] = -qr - a1 / tau_e + (da1_dmu * ua / tip + da1_dmuz * wa / tip) / tau_e + A_lon / tau_e * lon
        # [H] 4.1: dihedral term -(da1/dmu) v_a/(Omega R): the disc flaps away from a side wind.
        dx[I_B1] = -pr - b1 / tau_e - da1_dmu * va / tip / tau_e + B_lat / tau_e * lat

        # 3.4 Rotor forces and moments (thrust normal to the tip-path plane, small angles).
        X_mr = -T_mr * a1
        Y_mr = T_mr * b1
        Z_mr = -T_mr
        hub = p.hub_stiffness_n_m_rad + T_mr * p.hub_height_m
        L_mr = hub * b1
        M_mr = hub * a1

        # 3.5 Wake intensity on the tail surfaces (Eqs. 15.48-15.49).
        wake_den = V_imr - wa
        if wake_den > 0.0:
            ratio = ua / wake_den
            if ratio <= p.wake_ratio_start:
                K_lam = 0.0
            elif ratio >= p.wake_ratio_full:
                K_lam = p.wake_intensity_max
            else:
                K_lam = (
                    p.wake_intensity_max
                    * (ratio - p.wake_ratio_start)
                    / (p.wake_ratio_full - p.wake_ratio_start)
                )

        # 3.6 Tail rotor (Eqs. 15.43-15.47, 15.50), fin blockage f_t.
        l_tr, h_tr = p.tail_rotor_arm_m, p.tail_rotor_height_m
        tip_tr = p.tail_gear_ratio * omega * p.tail_rotor_radius_m
        w_tr = wa + l_tr * qr - K_lam * V_imr
        # [H] 4.5: mu_tr needs the square root (printed without it).
        mu_tr = math.sqrt(ua * ua + w_tr * w_tr) / tip_tr
        v_tr = va - l_tr * rr + h_tr * pr
        mu_z_tr = v_tr / tip_tr
        speed_ratio = tip_tr / p.tail_tip_speed_nominal_m_s
        density_ratio = rho / p.tail_curve_air_density_kg_m3
        curve_speed = mu_tr * p.tail_tip_speed_nominal_m_s
        # Y_dr ~ rho (Omega R)^2, Y_v ~ rho Omega R at fixed C_T derivatives (Eq. 15.46).
        force_per_pitch = (
            TAIL_CURVE_MASS_KG
            * _interp(curve_speed, TAIL_CURVE_SPEED_M_S, TAIL_CURVE_Y_DR_M_S2_RAD)
            * density_ratio
            * speed_ratio
            * speed_ratio
        )
        force_per_speed = (
            TAIL_CURVE_MASS_KG
            * _interp(curve_speed, TAIL_CURVE_SPEED_M_S, TAIL_CURVE_Y_V_PER_S)
            * density_ratio
            * speed_ratio
        )
        delta_r = tail_cmd + p.tail_pitch_trim_rad
        dyn_tr = rho * tip_tr * tip_tr * p.disc_area_tr_m2
        y_max = p.tail_blockage * p.tail_rotor_ct_max * dyn_tr
        Y_tr = _clip(force_per_pitch * delta_r + force_per_speed * v_tr, -y_max, y_max)
        N_tr = -Y_tr * l_tr
        L_tr = Y_tr * h_tr
        # Rotor's own thrust coefficient: the fin blockage f_t is divided out of the side force
        # ([H] leaves it open); thrust is positive toward -y.
        ct_tr = -Y_tr / (p.tail_blockage * dyn_tr)
        lambda0_tr = mu_z_tr - 2.0 * (
            2.0 * ct_tr / (p.tail_rotor_lift_slope_per_rad * p.sigma_tr)
            - delta_r * (1.0 / 3.0 + 0.5 * mu_tr * mu_tr)
        )
        V_itr = lambda0_tr * tip_tr
        cq_tr = ct_tr * (lambda0_tr - mu_z_tr) + p.tail_rotor_profile_drag * p.sigma_tr / 8.0 * (
            1.0 + 7.0 / 3.0 * mu_tr * mu_tr
        )
        Q_tr = cq_tr * dyn_tr * p.tail_rotor_radius_m

        # 3.8 Fuselage drag (centre of pressure at the c.g.).
        # [H] 4.3: vertical flow (w_a - V_imr), V_imr being positive down: a download in hover.
        # [H] 4.15: the final expressions (with their minus signs) are used, not the linear ones.
        w_fus = wa - V_imr
        v_fus = math.sqrt(ua * ua + va * va + w_fus * w_fus)
        X_fus = -0.5 * rho * p.fus_area_x_m2 * ua * v_fus
        Y_fus = -0.5 * rho * p.fus_area_y_m2 * va * v_fus
        Z_fus = -0.5 * rho * p.fus_area_z_m2 * w_fus * v_fus

        # 3.9 Vertical fin with magnitude-clip stall (Eqs. 15.35-15.38); it sits at the tail
        # rotor (l_tr, h_tr), [H] 4.11: l_tr is the longitudinal arm.
        v_vf = va - p.fin_wake_fraction * V_itr - l_tr * rr
        v_inf_tr = math.sqrt(ua * ua + w_tr * w_tr)
        q_fin = 0.5 * rho * p.fin_area_m2
        y_vf_max = q_fin * (v_inf_tr * v_inf_tr + v_vf * v_vf)
        Y_vf = _clip(-q_fin * (p.fin_lift_slope_per_rad * v_inf_tr + abs(v_vf)) * v_vf, -y_vf_max, y_vf_max)
        N_vf = -Y_vf * l_tr
        L_vf = Y_vf * h_tr

        # 3.10 Horizontal stabiliser with magnitude-clip stall (Eqs. 15.39-15.42).
        w_ht = wa + p.stab_arm_m * qr - K_lam * V_imr
        q_ht = 0.5 * rho * p.stab_area_m2
        z_ht_max = q_ht * (ua * ua + w_ht * w_ht)
        # [H] 4.2: leading minus sign, so a tail moving down gets an up-force (stabilising).
        Z_ht = _clip(
            -q_ht * (p.stab_lift_slope_per_rad * abs(ua) * w_ht + abs(w_ht) * w_ht), -z_ht_max, z_ht_max
        )
        M_ht = Z_ht * p.stab_arm_m

        # 3.7 Engine and governor (Eqs. 15.28-15.31).
        if p.governor_enabled > 0.5:
            error = c_rotor - omega_state
            raw = p.governor_kp_s_rad * error + p.governor_ki_per_rad * state[I_GOV]
            throttle = _clip(raw, 0.0, 1.0)
            # Anti-windup as conditional integration (continuous form of the source's reset):
            # stop integrating while saturated and the error drives further into saturation.
            if (raw >= 1.0 and error > 0.0) or (raw <= 0.0 and error < 0.0):
                dx[I_GOV] = 0.0
            else:
                dx[I_GOV] = error
        else:
            throttle = c_rotor
            dx[I_GOV] = 0.0
        P_e = p.engine_idle_power_w + (p.engine_max_power_w - p.engine_idle_power_w) * throttle
        Q_e = P_e / omega
    else:
        dx[I_A1] = 0.0
        dx[I_B1] = 0.0
        dx[I_GOV] = 0.0

    # 3.11 Rigid body (paper 16), gravity from the attitude; load force: all three components
    # (paper 17 prints Z_l only; F_u, F_v act on the c.g. as well).
    g = p.gravity_m_s2
    m = p.mass_kg
    Ixx, Iyy, Izz = p.inertia_xx_kg_m2, p.inertia_yy_kg_m2, p.inertia_zz_kg_m2
    dx[I_VEL] = v * rr - w * qr + g * R20 + (X_mr + X_fus + f_u) / m
    dx[I_VEL + 1] = w * pr - u * rr + g * R21 + (Y_mr + Y_fus + Y_tr + Y_vf + f_v) / m
    dx[I_VEL + 2] = u * qr - v * pr + g * R22 + (Z_mr + Z_fus + Z_ht + f_w) / m
    dx[I_RATES] = qr * rr * (Iyy - Izz) / Ixx + (L_mr + L_vf + L_tr + L_l) / Ixx
    dx[I_RATES + 1] = pr * rr * (Izz - Ixx) / Iyy + (M_mr + M_ht + M_l) / Iyy
    r_dot = pr * qr * (Ixx - Iyy) / Izz + (-Q_e + N_vf + N_tr) / Izz
    dx[I_RATES + 2] = r_dot
    if p.aero_enabled > 0.5:
        # [H] 4.4: -r_dot (Omega is relative to the airframe; the rotor turns clockwise seen
        # from above, i.e. about +z body), not the printed +r_dot.
        # [H] 4.10: I_rot is the parameter rotating_inertia_kg_m2 (default 0.095, the text's).
        dx[I_OMEGA] = -r_dot + (Q_e - Q_mr - p.tail_gear_ratio * Q_tr) / p.rotating_inertia_kg_m2
    else:
        dx[I_OMEGA] = 0.0

    # Quaternion kinematics q_dot = 1/2 q (x) (0, p, q, r); NED position rate = R v.
    dx[I_QUAT] = 0.5 * (-qx * pr - qy * qr - qz * rr)
    dx[I_QUAT + 1] = 0.5 * (qw * pr + qy * rr - qz * qr)
    dx[I_QUAT + 2] = 0.5 * (qw * qr - qx * rr + qz * pr)
    dx[I_QUAT + 3] = 0.5 * (qw * rr + qx * qr - qy * pr)
    dx[I_POS] = R00 * u + R01 * v + R02 * w
    dx[I_POS + 1] = R10 * u + R11 * v + R12 * w
    dx[I_POS + 2] = R20 * u + R21 * v + R22 * w

    if want_out:
        out[O_THRUST_N] = T_mr
        out[O_ROTOR_TORQUE_N_M] = Q_mr
        out[O_ROTOR_POWER_W] = Q_mr * omega_state
        out[O_INDUCED_VELOCITY_M_S] = V_imr
        out[O_LAMBDA0] = lambda0
        out[O_MU] = mu
        out[O_MU_Z] = mu_z
        out[O_THRUST_COEFF] = ct
        out[O_THROTTLE] = throttle
        out[O_ENGINE_POWER_W] = P_e
        out[O_ENGINE_TORQUE_N_M] = Q_e
        out[O_TAIL_FORCE_N] = Y_tr
        out[O_TAIL_TORQUE_N_M] = Q_tr
        out[O_TAIL_POWER_W] = Q_tr * p.tail_gear_ratio * omega_state
        out[O_TAIL_INDUCED_VELOCITY_M_S] = V_itr
        out[O_WAKE_FACTOR] = K_lam
        out[O_FIN_FORCE_N] = Y_vf
        out[O_STAB_FORCE_N] = Z_ht
        out[O_STAB_PITCH_MOMENT_N_M] = M_ht
        out[O_FUS_FORCE_N] = X_fus
        out[O_FUS_FORCE_N + 1] = Y_fus
        out[O_FUS_FORCE_N + 2] = Z_fus
        out[O_AIRSPEED_BODY_M_S] = ua
        out[O_AIRSPEED_BODY_M_S + 1] = va
        out[O_AIRSPEED_BODY_M_S + 2] = wa
        out[O_LOAD_FORCE_BODY_N] = f_u
        out[O_LOAD_FORCE_BODY_N + 1] = f_v
        out[O_LOAD_FORCE_BODY_N + 2] = f_w
        out[O_LOAD_MOMENT_BODY_N_M] = L_l
        out[O_LOAD_MOMENT_BODY_N_M + 1] = M_l
        out[O_LOAD_MOMENT_BODY_N_M + 2] = 0.0
        out[O_MR_MOMENT_N_M] = L_mr
        out[O_MR_MOMENT_N_M + 1] = M_mr
        out[O_TAIL_ROLL_YAW_N_M] = L_tr
        out[O_TAIL_ROLL_YAW_N_M + 1] = N_tr
        out[O_FIN_ROLL_YAW_N_M] = L_vf
        out[O_FIN_ROLL_YAW_N_M + 1] = N_vf
        out[O_FLAP_TIME_CONSTANT_S] = tau_e
        out[O_INFLOW_ITERATIONS] = n_inflow
        out[O_ENGINE_SPEED_RAD_S] = p.engine_gear_ratio * omega_state
        out[O_SURFACES] = col
        out[O_SURFACES + 1] = lon
        out[O_SURFACES + 2] = lat
        out[O_SURFACES + 3] = tail_cmd + p.tail_pitch_trim_rad


@njit(cache=True)
def derivative(
    state: np.ndarray, cmd: np.ndarray, wind_ned: np.ndarray, load_force_ned: np.ndarray, p: XCellKernel
) -> np.ndarray:
    """State derivative (STATE_SIZE,) for state (STATE_SIZE,), commands (5,) [rad, rad, rad, rad,
    rad/s or -], wind_ned (3,) air velocity in NED [m/s] and load_force_ned (3,) force of the
    cable on the spherical joint, NED [N]; p = XCellParams.kernel()."""
    dx = np.empty(STATE_SIZE)
    _evaluate(state, cmd, wind_ned, load_force_ned, p, dx, dx, False)
    return dx


@njit(cache=True)
def outputs(
    state: np.ndarray, cmd: np.ndarray, wind_ned: np.ndarray, load_force_ned: np.ndarray, p: XCellKernel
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
    p: XCellKernel,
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
def joint_position_ned(state: np.ndarray, p: XCellKernel) -> np.ndarray:
    """Position (3,) of the spherical cable joint, l_l below the c.g. on the body z axis, NED [m]."""
    return joint_position_at_ned(state, p.joint_offset_m)


@njit(cache=True)
def joint_velocity_ned(state: np.ndarray, p: XCellKernel) -> np.ndarray:
    """Velocity (3,) of the spherical joint, NED [m/s]: R (v + omega x [0, 0, l_l])."""
    return joint_velocity_at_ned(state, p.joint_offset_m)


@njit(cache=True)
def servo_steady_state(state: np.ndarray, cmd: np.ndarray, p: XCellKernel) -> None:
    """Set the servo states of state (in place) to their steady state for commands cmd (5,)."""
    c = saturate_command(cmd, p)
    for i, j in ((I_SERVO_COL, C_COLLECTIVE), (I_SERVO_LON, C_LON_CYCLIC), (I_SERVO_LAT, C_LAT_CYCLIC)):
        state[i + SERVO_POS] = c[j]
        state[i + SERVO_RATE] = 0.0
        state[i + SERVO_OUT] = c[j]
    state[I_SERVO_TAIL + SERVO_POS] = c[C_TAIL_PITCH]
    state[I_SERVO_TAIL + SERVO_RATE] = 0.0
