"""Cables and payload as an object, and their static hanging equilibrium.

``CableSystem`` holds the state arrays of ``cable_kernel`` (ENU, SI units) and steps them;
``hanging_equilibrium`` gives a state at rest under given anchors (the joints under the
helicopters), solved by Newton's method on the static force balance of every point mass.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.optimize
import scipy.sparse
import scipy.sparse.linalg

from nsb_transport.cables import cable_kernel
from nsb_transport.cables.cable_params import AirGroundParams, CableParams, CableSystemParams, PayloadParams

# Table I defaults, shared by the signatures below.
TABLE_I_CABLE = CableParams()
TABLE_I_PAYLOAD = PayloadParams()
TABLE_I_AIR_GROUND = AirGroundParams()


class CableState(NamedTuple):
    """State of n cables of M masses and the payload (ENU world frame)."""

    mass_pos_enu: np.ndarray  # (n, M, 3) [m]
    mass_vel_enu: np.ndarray  # (n, M, 3) [m/s]
    payload_pos_enu: np.ndarray  # (3,) [m]
    payload_vel_enu: np.ndarray  # (3,) [m/s]


def _anchors(anchor_pos_enu: np.ndarray) -> np.ndarray:
    anchors = np.array(anchor_pos_enu, dtype=float)
    if anchors.ndim != 2 or anchors.shape[1] != 3 or anchors.shape[0] < 1:
        raise ValueError(f"anchor_pos_enu must have shape (n, 3) with n >= 1, got {anchors.shape}")
    if not np.all(np.isfinite(anchors)):
        raise ValueError("anchor_pos_enu must be finite")
    return anchors


def _wind(wind_enu: np.ndarray | None) -> np.ndarray:
    wind = np.zeros(3) if wind_enu is None else np.array(wind_enu, dtype=float)
    if wind.shape != (3,) or not np.all(np.isfinite(wind)):
        raise ValueError(f"wind_enu must be 3 finite numbers [m/s], got {wind_enu!r}")
    return wind


def _smallest_enclosing_radius(anchors: np.ndarray) -> float:
    """Radius [m] of the smallest ball containing all anchors (SLSQP on the minimax problem)."""
    if anchors.shape[0] == 1:
        return 0.0
    centre0 = anchors.mean(axis=0)
    r2_0 = float(np.max(np.sum((anchors - centre0) ** 2, axis=1)))
    result = scipy.optimize.minimize(
        lambda x: x[3],
        np.append(centre0, r2_0),
        jac=lambda x: np.array([0.0, 0.0, 0.0, 1.0]),
        constraints=[{"type": "ineq", "fun": lambda x: x[3] - np.sum((anchors - x[:3]) ** 2, axis=1)}],
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 200},
    )
    return float(np.sqrt(max(result.x[3], 0.0)))


def _static_forces(
    x: np.ndarray,
    anchors: np.ndarray,
    cable: CableParams,
    k: float,
    g: float,
    mass_ext: np.ndarray,
    payload_ext: np.ndarray,
    mass_kg: float,
    payload_kg: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Residual forces [N] (n, M, 3) and (3,) and the link geometry, for positions x."""
    n, m_count = anchors.shape[0], cable.n_masses
    mass_pos = x[: n * m_count * 3].reshape(n, m_count, 3)
    payload_pos = x[n * m_count * 3 :]
    starts = np.concatenate([anchors[:, None, :], mass_pos], axis=1)
    ends = np.concatenate([mass_pos, np.broadcast_to(payload_pos, (n, 1, 3))], axis=1)
    d = ends - starts
    length = np.linalg.norm(d, axis=2)
    u = d / length[..., None]
    tension = k * (length - cable.rest_length_m)
    link_force = tension[..., None] * u  # on the start of each link
    mass_force = mass_ext + link_force[:, 1:, :] - link_force[:, :-1, :]
    mass_force[..., 2] -= mass_kg * g
    payload_force = payload_ext - link_force[:, -1, :].sum(axis=0)
    payload_force[2] -= payload_kg * g
    return mass_force, payload_force, u, length, tension


def _stiffness(
    u: np.ndarray, length: np.ndarray, tension: np.ndarray, k: float, n: int, m_count: int
) -> scipy.sparse.csc_matrix:
    """Tangent stiffness -dF/dx (sparse) of all links: k u u^T + (T / l)(I - u u^T) per link."""
    uu = u[..., :, None] * u[..., None, :]
    eye = np.eye(3)
    blocks = k * uu + (tension / length)[..., None, None] * (eye - uu)  # (n, M+1, 3, 3)
    payload_node = n * m_count
    node = np.arange(n * m_count).reshape(n, m_count)
    start_node = np.concatenate([np.full((n, 1), -1), node], axis=1)
    end_node = np.concatenate([node, np.full((n, 1), payload_node)], axis=1)
    rows, cols, vals = [], [], []
    comp_r, comp_c = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    for a_node, b_node, sign in (
        (start_node, start_node, 1.0),
        (end_node, end_node, 1.0),
        (start_node, end_node, -1.0),
        (end_node, start_node, -1.0),
    ):
        keep = (a_node >= 0) & (b_node >= 0)
        ra = a_node[keep][:, None, None] * 3 + comp_r
        cb = b_node[keep][:, None, None] * 3 + comp_c
        rows.append(ra.ravel())
        cols.append(cb.ravel())
        vals.append((sign * blocks[keep]).ravel())
    size = 3 * (payload_node + 1)
    return scipy.sparse.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(size, size)
    )


def _sagged_chain(anchor: np.ndarray, payload: np.ndarray, cable: CableParams) -> np.ndarray:
    """Initial guess (M, 3) [m]: straight if the cable is taut, else a parabola hanging down
    with the cable's length."""
    m_count = cable.n_masses
    t = np.arange(1, m_count + 1) / (m_count + 1)
    straight = anchor + t[:, None] * (payload - anchor)
    if np.linalg.norm(payload - anchor) >= cable.length_m:
        return straight
    shape = 4.0 * t * (1.0 - t)
    down = np.array([0.0, 0.0, -1.0])

    def excess_length(sag: float) -> float:
        pts = np.vstack([anchor, straight + sag * shape[:, None] * down, payload])
        return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) - cable.length_m

    sag = scipy.optimize.brentq(excess_length, 0.0, cable.length_m)
    return straight + sag * shape[:, None] * down


def straight_cable_payload(
    anchor_pos_enu: np.ndarray,
    cable: CableParams = TABLE_I_CABLE,
    payload: PayloadParams = TABLE_I_PAYLOAD,
    env: AirGroundParams = TABLE_I_AIR_GROUND,
    payload_ext_n: np.ndarray | None = None,
) -> np.ndarray:
    """Payload position (3,) [m, ENU] hanging from anchors (n, 3) [m] on straight massless
    springs of the cables' axial stiffness k / (M + 1), each cable's half mass lumped at the
    payload, tension only; ``payload_ext_n`` (3,) [N] an extra steady load on the payload."""
    anchors = _anchors(anchor_pos_enu)
    n = anchors.shape[0]
    k_cable = cable.spring_rate_n_m / (cable.n_masses + 1)
    weight = np.array([0.0, 0.0, -(payload.mass_kg + 0.5 * n * cable.mass_kg) * env.gravity_m_s2])
    if payload_ext_n is not None:
        weight = weight + payload_ext_n

    def reduced_energy(q: np.ndarray) -> tuple[float, np.ndarray]:
        d = q - anchors
        dist = np.linalg.norm(d, axis=1)
        stretch = np.maximum(dist - cable.length_m, 0.0)
        value = 0.5 * k_cable * np.sum(stretch**2) - weight @ q
        grad = k_cable * np.sum((stretch / dist)[:, None] * d, axis=0) - weight
        return value, grad

    guess = anchors.mean(axis=0) - np.array([0.0, 0.0, cable.length_m + 0.1])
    return scipy.optimize.minimize(reduced_energy, guess, jac=True, method="BFGS", options={"gtol": 1e-10}).x


def hanging_equilibrium(
    anchor_pos_enu: np.ndarray,
    cable: CableParams = TABLE_I_CABLE,
    payload: PayloadParams = TABLE_I_PAYLOAD,
    env: AirGroundParams = TABLE_I_AIR_GROUND,
    wind_enu: np.ndarray | None = None,
    force_tolerance_n: float = 1e-8,
) -> CableState:
    """Static equilibrium of the payload hanging from fixed anchors (n, 3) [m, ENU].

    Balances, on every point mass, the link springs, gravity and the steady wind load of a body
    at rest in wind ``wind_enu`` [m/s] (drag (18) and air friction). The ground is not part of
    the balance. Returns a ``CableState`` with zero velocities whose largest force residual is
    below force_tolerance_n [N].

    Raises ValueError when no point lies within one cable length of all anchors (anchors too
    far apart), or when the equilibrium payload would touch the ground.
    """
    anchors = _anchors(anchor_pos_enu)
    wind = _wind(wind_enu)
    n, m_count = anchors.shape[0], cable.n_masses
    radius = _smallest_enclosing_radius(anchors)
    if radius > cable.length_m:
        raise ValueError(
            f"anchor_pos_enu too far apart for the cable length: the payload must be within "
            f"{cable.length_m} m of all anchors, the closest point is {radius:.3f} m from one"
        )
    kp = CableSystemParams(cable, payload, env).kernel()
    g, k = env.gravity_m_s2, cable.spring_rate_n_m
    # A body at rest in wind feels drag kd |w| w (18) and air friction c w; links share theirs
    # half/half with their ends (the anchor's half does not enter the balance).
    link_drag = kp.link_drag_n_s2_m2 * np.linalg.norm(wind) * wind
    air_friction = env.air_friction_n_s_m * kp.air_friction_relative_to_air * wind
    mass_ext = np.broadcast_to(link_drag + air_friction, (n, m_count, 3)).copy()
    payload_ext = kp.payload_drag_n_s2_m2 * np.linalg.norm(wind) * wind + air_friction
    payload_ext = payload_ext + 0.5 * n * link_drag

    # Initial guess: straight (or sagging) chains to the straight-spring payload position.
    payload0 = straight_cable_payload(anchors, cable, payload, env, payload_ext)
    x = np.concatenate([np.vstack([_sagged_chain(a, payload0, cable) for a in anchors]).ravel(), payload0])

    def residual(x_vec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        mass_force, payload_force, u, length, tension = _static_forces(
            x_vec, anchors, cable, k, g, mass_ext, payload_ext, cable.link_mass_kg, payload.mass_kg
        )
        return np.concatenate([mass_force.ravel(), payload_force]), u, length, tension

    r, u, length, tension = residual(x)
    for _ in range(100):
        if np.max(np.abs(r)) < force_tolerance_n:
            break
        stiffness = _stiffness(u, length, tension, k, n, m_count)
        # Newton on F(x) = 0 (dx = K^-1 F), regularised if K is not positive definite along dx.
        shift = 0.0
        while True:
            matrix = stiffness + shift * scipy.sparse.identity(stiffness.shape[0], format="csc")
            dx = scipy.sparse.linalg.spsolve(matrix, r)
            if np.all(np.isfinite(dx)) and r @ dx > 0.0:
                break
            shift = max(10.0 * shift, 1e-3 * k)
        step = 1.0
        while step > 1e-6:
            r_new, u_new, length_new, tension_new = residual(x + step * dx)
            if np.linalg.norm(r_new) < np.linalg.norm(r):
                break
            step *= 0.5
        x = x + step * dx
        r, u, length, tension = r_new, u_new, length_new, tension_new
    if not np.max(np.abs(r)) < force_tolerance_n:
        raise RuntimeError(f"hanging_equilibrium did not converge: residual {np.max(np.abs(r)):.3e} N")

    mass_pos = x[: n * m_count * 3].reshape(n, m_count, 3).copy()
    payload_pos = x[n * m_count * 3 :].copy()
    bottom_m = payload_pos[2] - 0.5 * payload.edge_m
    if bottom_m <= env.ground_height_m:
        raise ValueError(
            f"anchor_pos_enu too low: the hanging payload's bottom ({bottom_m:.3f} m) "
            f"would be at or below the ground ({env.ground_height_m} m)"
        )
    return CableState(mass_pos, np.zeros_like(mass_pos), payload_pos, np.zeros(3))


class CableSystem:
    """n cables of M masses and the shared payload, stepped with ``cable_kernel.advance``.

    n_substeps: velocity-Verlet sub-steps per ``step``; None picks the stable count for each dt
    from ``CableSystemParams.stable_substeps`` (4 for Table I at 1 ms).
    """

    def __init__(
        self,
        state: CableState,
        anchor_pos_enu: np.ndarray,
        cable: CableParams = TABLE_I_CABLE,
        payload: PayloadParams = TABLE_I_PAYLOAD,
        env: AirGroundParams = TABLE_I_AIR_GROUND,
        n_substeps: int | None = None,
    ) -> None:
        anchors = _anchors(anchor_pos_enu)
        n, m_count = anchors.shape[0], cable.n_masses
        self.params = CableSystemParams(cable, payload, env)
        self._kernel_params = self.params.kernel()
        shapes = {
            "mass_pos_enu": (n, m_count, 3),
            "mass_vel_enu": (n, m_count, 3),
            "payload_pos_enu": (3,),
            "payload_vel_enu": (3,),
        }
        arrays = {}
        for name, shape in shapes.items():
            value = np.array(getattr(state, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"state.{name} must be finite with shape {shape}, got {value.shape}")
            arrays[name] = value
        if n_substeps is not None and not (isinstance(n_substeps, int) and n_substeps >= 1):
            raise ValueError(f"n_substeps must be None or an integer >= 1, got {n_substeps!r}")
        self.n_substeps = n_substeps
        self.mass_pos_enu = arrays["mass_pos_enu"]
        self.mass_vel_enu = arrays["mass_vel_enu"]
        self.payload_pos_enu = arrays["payload_pos_enu"]
        self.payload_vel_enu = arrays["payload_vel_enu"]
        self.anchor_pos_enu = anchors
        self.anchor_vel_enu = np.zeros((n, 3))
        self.cable_force_n = np.zeros((n, 3))
        cable_kernel.first_link_forces(
            self.anchor_pos_enu,
            self.anchor_vel_enu,
            self.mass_pos_enu,
            self.mass_vel_enu,
            self.payload_pos_enu,
            self.payload_vel_enu,
            np.zeros(3),
            self._kernel_params,
            self.cable_force_n,
        )

    @classmethod
    def hanging(
        cls,
        anchor_pos_enu: np.ndarray,
        cable: CableParams = TABLE_I_CABLE,
        payload: PayloadParams = TABLE_I_PAYLOAD,
        env: AirGroundParams = TABLE_I_AIR_GROUND,
        n_substeps: int | None = None,
        wind_enu: np.ndarray | None = None,
    ) -> CableSystem:
        """A system at rest in its static equilibrium under anchors (n, 3) [m, ENU]."""
        state = hanging_equilibrium(anchor_pos_enu, cable, payload, env, wind_enu)
        return cls(state, anchor_pos_enu, cable, payload, env, n_substeps)

    @property
    def n_cables(self) -> int:
        """Number of cables (= vehicles)."""
        return self.mass_pos_enu.shape[0]

    def substeps_for(self, dt_s: float) -> int:
        """Sub-steps used for an outer step of dt_s [s]."""
        if self.n_substeps is not None:
            return self.n_substeps
        return self.params.stable_substeps(dt_s, n_cables=self.n_cables)

    def step(
        self, anchor_start_enu: np.ndarray, anchor_end_enu: np.ndarray, wind_enu: np.ndarray, dt_s: float
    ) -> np.ndarray:
        """Advance by dt_s [s] while the anchors (n, 3) [m, ENU] move linearly from start to end
        in wind wind_enu (3,) [m/s]. Returns F_i (n, 3) [N, ENU]: the mean force of each cable on
        its helicopter's joint over the step (a view, overwritten by the next step)."""
        start = np.ascontiguousarray(anchor_start_enu, dtype=float)
        end = np.ascontiguousarray(anchor_end_enu, dtype=float)
        wind = np.ascontiguousarray(wind_enu, dtype=float)
        if start.shape != (self.n_cables, 3) or end.shape != (self.n_cables, 3) or wind.shape != (3,):
            raise ValueError(
                f"anchors must be ({self.n_cables}, 3) and wind_enu (3,), "
                f"got {start.shape}, {end.shape}, {wind.shape}"
            )
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0 [s], got {dt_s!r}")
        cable_kernel.advance(
            start,
            end,
            self.mass_pos_enu,
            self.mass_vel_enu,
            self.payload_pos_enu,
            self.payload_vel_enu,
            wind,
            self._kernel_params,
            dt_s,
            self.substeps_for(dt_s),
            self.cable_force_n,
        )
        self.anchor_pos_enu = end.copy()
        self.anchor_vel_enu = (end - start) / dt_s
        return self.cable_force_n

    def energy_j(self) -> float:
        """Mechanical energy [J] (kinetic + springs + gravity with z = 0 datum + ground)."""
        return cable_kernel.energy(
            self.anchor_pos_enu,
            self.mass_pos_enu,
            self.mass_vel_enu,
            self.payload_pos_enu,
            self.payload_vel_enu,
            self._kernel_params,
        )

    def link_lengths_m(self) -> np.ndarray:
        """Lengths (n, M + 1) [m] of all links, anchor side first."""
        n = self.n_cables
        starts = np.concatenate([self.anchor_pos_enu[:, None, :], self.mass_pos_enu], axis=1)
        ends = np.concatenate([self.mass_pos_enu, np.broadcast_to(self.payload_pos_enu, (n, 1, 3))], axis=1)
        return np.linalg.norm(ends - starts, axis=2)
