"""Gains and thresholds of the null-space formation controller (Sections IV-V), with defaults
chosen for the paper's scenario (4 X-Cell helicopters, 4 m square, 6 m cables, ~49 N load,
figure-eight at nu*_max = 2.5 m/s, LiDAR of 40 m range).

The paper gives none of these values. Diagonal design matrices are given by their diagonals
(tuples of 3) or, where all axes share a value, by a scalar. With the defaults every tanh term is
bounded, so each commanded velocity axis stays below nu*_max + K_l,1 + 2 K_r,1 (n-1)/n (5.0 m/s
for n = 4) plus the payload swing term |h-dot| and, when pairs are too close, task 1.
"""

from __future__ import annotations

from dataclasses import dataclass

LOAD_LAWS = ("scheduled", "paper")
END_SLOWDOWN_PROFILES = ("smooth", "linear")
"""Shapes of nu*'s slowdown before an open path's end, see ``ControllerParams.end_slowdown_profile``."""
"""Forms of the load-distribution law (7), see ``ControllerParams.load_law``."""
TABLE_I_CABLE_STIFFNESS_N_M = 10000.0 / 40.0
"""Axial stiffness of a Table I cable [N/m]: 40 links of 10000 N/m in series."""


@dataclass(frozen=True)
class ControllerParams:
    """Controller parameters; the equation each one belongs to is given in brackets."""

    rate_hz: float = 60.0
    """Controller update rate [Hz] (VI-C). The loop runs the controller at this rate
    (``Scenario.rates.controller_hz``); the controller itself counts updates, so this sets the
    moving-average window in time (``force_filter_window`` / rate_hz) and the altitude step of (7)
    per second (``altitude_gain_m`` per update)."""

    # --- Path following (8) and payload task of (14)
    speed_max_m_s: float = 2.5
    """nu*_max, desired payload speed on the path [m/s] (8)."""
    speed_gain_1: float = 1.0
    """k_l,1 [-] (8): nu* drops to nu*_max / (1 + k_l,1) far from the path."""
    speed_gain_2_1_m: float = 0.5
    """k_l,2 [1/m] (8)."""
    path_gain_m_s: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Diagonal of K_l,1 [m/s] (14): bound of the path-error correction per axis."""
    path_gain_2_1_m: tuple[float, float, float] = (0.5, 0.5, 0.5)
    """Diagonal of K_l,2 [1/m] (14); small-error gain K_l,1 K_l,2 = 0.5 1/s."""
    path_offset_across_path: bool = True
    """The path offset of (10) keeps only its part across the path (``avoidance.offset_across_path``;
    not in the paper; false: (10) as printed). (10) saturates
    the lateral force per world axis, so a force across a path that runs off the world axes
    gives an offset turned partly along the path: beside a tower on a path heading -75 deg, 1.2 m
    of a 4.6 m offset pointed back along it, and the path task pulled the payload back toward
    that reference while nu* drove it on (issue 9's sweep: fleets crawled past obstacles at a
    third of nu* for 100 s, and four runs ended at their time bound 2-7 m short). A line past a
    tower (test_controller_safety): the end in 75 s instead of 12 m short at 86 s. On the
    paper's scenario (whose path runs off the axes too) RMS outside the zones 0.347 m, not 0.350."""
    path_integral_gain_1_s2: float = 0.05
    """K_i [1/s^2]: K_i times the integral of the path error across the path joins the payload
    demand of (14) (``objectives.PathIntegral``; not in the paper; 0: off, as
    ``scenarios/paper.yaml`` keeps it). (14) steers the payload by its error alone, so whatever
    the fleet does not deliver of v* stays as an error: in a steady turn the vehicles' lag leaves
    the payload outside the curve for the whole lap (two vehicles on a calm 20 m circle at 2 m/s:
    0.29 m; the sweep's two-vehicle circles and helices in wind 0.5-0.67 m RMS outside the zones,
    the fleet's mean 0.4-0.5 m out too). The integral removes it (0.02 m; those sweep samples
    0.33-0.39 m). It is taken in the path's frame, horizontal normal to the heading and vertical,
    where a turn is a steady error: in world axes the error turns at the lap rate, near the PI
    zero, and the term made the circle worse (0.35 m). 0.05 puts the zero at K_i / (K_l,1 K_l,2)
    = 0.1 rad/s, a decade below the payload's pendulum (1-1.8 rad/s on 3-10 m cables). A large
    start error winds it up: perfect vehicles started 3.6 m off the paper's path overshoot by
    0.13 m at 20 s, gone by 50 s (0.05 m without it)."""
    path_integral_limit_m_s: float = 0.5
    """Largest |K_i integral| per axis [m/s] (``path_integral_gain_1_s2``), half the proportional
    term's bound K_l,1: what a turn or a steady wind asks of it is a few tenths of a m/s; the
    integral holds while the avoidance acts, so an obstacle leaves nothing to unwind."""
    swing_rate_gain: float = -1.0
    """Factor of h-dot in the payload demand of (14), h = mean position - payload position [-]. The
    paper prints -h-dot (default); inverting (3) exactly would give +h-dot, but with lagging vehicles
    and a swinging payload +1 is violently unstable and -1 the better choice. 0 drops the term."""
    swing_rate_filter_s: float = 0.2
    """Time constant of each of two first-order low-pass stages that h-dot passes before the
    ``swing_rate_gain`` term of (14) [s] (not in the paper; 0: off, as ``scenarios/paper.yaml``
    keeps it). The term moves the fleet with the payload's velocity relative to it, which damps
    the pendulum (0.16-0.27 Hz on 3-10 m cables) but also feeds the payload's fast modes in the
    web of cables, where the fleet's lag turns it into pumping: six vehicles holding 1.3 kg on
    9 m cables in hover (issue 9's sample 134) grew a 2.4 Hz sideways oscillation of the payload
    (4.9 Hz in the cable forces) to 7 N peak to peak, and none with the term filtered (0.003 N).
    At 0.2 s the two stages pass the pendulum with 11-19 deg of lag and 0.93-0.98 of its gain,
    and keep 0.1 of it at 2.4 Hz (0.1 s held that case too, 0.05 s did not). Formations on one
    line (two vehicles) have no such web and keep h-dot unfiltered: there it is part of the
    pendulum's damping (sample 2, two vehicles, 7.4 kg on 4.7 m cables: 0.87 N in the cable
    forces unfiltered, 1.0-1.26 N at 0.05-0.2 s)."""
    swing_damping_gain_1_s: float = 1.0
    """g [1/s]: -g (h_xy - its low-pass) joins the payload demand of (14) (not in the paper; 0:
    off, as ``scenarios/paper.yaml`` keeps it). Two vehicles hold the payload as a pendulum
    about the line through their joints; steering the mean by the payload's position error
    K through the pendulum gives (1 - c) s^3 + omega^2 s + omega^2 K = 0 with the h-dot factor
    c of ``swing_rate_gain``, no s^2 term, unstable for every K and c: issue 9's two-vehicle
    runs swung with a growing 5.5 s period, 2.8 m after 80 s on 7.4 m cables. Moving the mean
    toward the payload's side adds g s^2, stable for g (1 + D) > K (D = 0 here): g = 1 is twice
    K_l,1 K_l,2 = 0.5 1/s. It acts only for formations on one line (two vehicles;
    ``controller.COLLINEAR_SPAN_RATIO``): three or more vehicles off a line hold the payload in
    place, and there the term only pulled the fleet back toward its payload as it trailed through
    the turns (five vehicles on a figure-eight took 236 s instead of 167 s, path RMS 1.19 m). The
    low-pass (``swing_washout_s``) keeps the steady trail of the payload in wind or drag out of
    it."""
    swing_washout_s: float = 8.0
    """Time constant [s] of the low-pass taken from h_xy in ``swing_damping_gain_1_s``: the
    steady part is removed, the pendulum's (3.5-6.3 s periods for 3-10 m cables) passes with
    less than 25 deg of phase and 3 % of gain lost."""
    end_slowdown_distance_m: float = 36.0
    """On open paths nu* is scaled down over this distance before the end [m] (not in the paper),
    in the shape of ``end_slowdown_profile``, so that the payload stops at the end."""
    end_slowdown_profile: str = "smooth"
    """Shape of that slowdown: with x = (L - s) / ``end_slowdown_distance_m`` clipped to [0, 1],
    nu* is scaled by x (2 - x) ("smooth", default) or by x ("linear", session 5's profile at
    12 m, kept by ``scenarios/paper.yaml``). "linear" brakes hardest at its start, nu*_max^2 / D
    at once; "smooth" starts braking at zero, peaks at 0.77 nu*_max^2 / D (x = 0.42) and
    approaches the end at twice the rate (time constant D / (2 nu*)). A stop tilts the payload's
    apparent weight forward by atan(a / g) and moves the load between the cables faster than (7)
    follows: issue 9's sweep ended light payloads 5-6 pp off their shares in the last 10 s (12 m
    linear: 0.29-0.48 m/s^2 at 1.9-2.5 m/s). At 36 m the smooth stop brakes at most 0.12-0.13 m/s^2
    there and reaches the end with the time constant of 12 m linear at 1.5 x nu*."""
    turn_acceleration_max_m_s2: float = 0.3
    """Largest centripetal acceleration nu*^2 kappa of the payload in turns [m/s^2] (not in the
    paper; 0: off, as ``scenarios/paper.yaml`` keeps it). nu* is capped at
    sqrt(a (1 / kappa_j + 2 d_j)) over the curvatures kappa_j of the path's horizontal projection
    at d_j = 0 .. ``turn_lookahead_m`` ahead, so the payload slows before a turn, braking at a
    too. A turn tilts the payload's apparent weight by atan(a / g) and moves the load between
    the cables faster than (7) follows: issue 9's sweep flew figure-eights with turns of 3-4 m
    radius at up to 2.5 m/s (1.6-2 m/s^2; the paper's r = 60 m turns take 0.83 m/s^2), and the
    shares left their targets by 10-20 pp in each turn, the path error by ~1 m. 0.3 m/s^2 is
    1.7 deg of swing: 1 m/s through a 3.3 m turn, unchanged on turns of over 21 m at 2.5 m/s."""
    turn_lookahead_m: float = 15.0
    """How far ahead on the path the turn limit looks [m] (``turn_acceleration_max_m_s2``),
    sampled at ``TURN_SAMPLES`` points: braking from 2.5 m/s to 1 m/s at 0.3 m/s^2 takes 8.75 m."""
    tracker_window_m: float = 5.0
    """Arc length searched each side of the previous s(t) [m] (IV-C, local closest point)."""
    tracker_step_m: float = 0.25
    """Coarse sampling step of that search [m]."""
    heading_rate_step_m: float = 0.5
    """Arc-length step of the central difference giving d psi*/ds [m]; psi*-dot = (d psi*/ds) nu*."""

    # --- Formation task of (14) and load distribution (7)
    formation_gain_m_s: float = 1.0
    """K_r,1 (scalar times identity) [m/s] (14)."""
    formation_gain_2_1_m: float = 1.0
    """K_r,2 [1/m] (14)."""
    altitude_gain_m: float = 0.2
    """k_w,1 [m] (7): largest altitude correction per update."""
    load_law: str = "scheduled"
    """Form of the load-distribution law (7): "scheduled" (default) or "paper". "paper" is (7) as
    printed with the fixed k_w,2 of ``force_gain_1_n``: its small-signal loop gain
    K_r1 K_r2 k_w1 k_w2 (dF_i/dz_i) / rho_i grows with the load path's stiffness and with 1/rho_i,
    and small shares or stiff loads drive it into a limit cycle of the cable forces (issue 9:
    6.7 N peak to peak at 1.75 Hz for five vehicles at rho = 0.15). "scheduled" schedules k_w,2
    per vehicle as k_w2,i = a rho_i / (K_r1 K_r2 k_w1 S_i), a = ``share_loop_gain_1_s`` and S_i the
    estimate of dF_i/dz_i (``load_stiffness_n_m``): the argument of (7) becomes
    a (f_i - rho_i sum f) / (K_r1 K_r2 k_w1 S_i), the altitude demand a times the height change
    that would remove the share error, and the loop gain near the payload's modes is a whatever
    the fleet, shares, payload and cables."""
    share_loop_gain_1_s: float = 4.0
    """a [1/s] of the scheduled (7) (``load_law``): the share loop's gain where it meets the
    payload's swing and bounce modes on the cables (1-2 Hz, lightly damped in hover), since S_i
    is the stiffness with the payload held (``cables.load_stiffness``); at lower frequencies,
    where the payload moves, the loop is slower by the ratio of the static stiffness to S_i
    (0.15-0.6). Hover with the shares changed to max/min 1.5-2, band 0.5-5 Hz peak to peak over
    30 s (test_controller_safety): 2 vehicles / 6 kg / 4 m cables, 3 / 8 kg / 4 m and 3 / 2 kg /
    6 m (the static stiffness 7-10x below S_i) <= 0.04 N up to a = 8; 5 / 7 kg / 7 m 0.000 N at
    8; 8 / 10 kg / 6 m (S_i 133 N/m, cables 40 deg from the vertical, the stiffest case found)
    0.005 N at 6 and a 9 N limit cycle at 8. a = 4 keeps a gain margin of 1.5-2 on that case and
    more on the rest. On the paper's scenario the printed law's fixed k_w2 gives ~1.4x more
    low-frequency gain than a = 4, and the shares in its windy lobe stay within 4.4 pp instead
    of 6.5 pp (scenarios/paper.yaml keeps ``load_law: paper``)."""
    share_loop_bounce_fraction: float = 0.4
    """Where the payload's bounce on its cables is fast, a of the scheduled (7) is raised to
    this fraction of the bounce frequency omega_b = sqrt(sum S_i / m) [-] (m the mass the
    cables hold: ``NsbController``'s ``load_mass_kg``), within ``share_loop_gain_1_s`` ..
    ``share_loop_gain_max_1_s``; 0: a = ``share_loop_gain_1_s`` always. The limit cycles of (7)
    sit at the bounce mode (the stiffest case: omega_b = 10.1 rad/s, a cycle from a = 8, none at
    6; the printed law's on five vehicles at 1.7 Hz, omega_b = 11.7 rad/s), so its margin scales
    with omega_b: 0.4 gives that case a = 4.05. Light payloads bounce fast (2 kg on five 8 m
    cables: 22.6 rad/s, a = 9.0) and at a = 4 their shares recovered from each turn over
    10-20 s, 10-20 pp off (issue 9's sweep: 54 of 200 samples failed on the shares, most below
    3 kg)."""
    share_loop_gain_max_1_s: float = 12.0
    """Upper bound of the raised a [1/s] (``share_loop_bounce_fraction``): the vehicles' own
    vertical lag, not the bounce, limits a beyond it (tried up to 12 on 1.2-2 kg payloads)."""
    share_tilt_gain_1_s: float = 1.0
    """b [1/s]: the gain the load-distribution law (7) has on the formation's tilt at low
    frequency, its own term topped up by a tilt term (not in the paper; 0: off, as
    ``scenarios/paper.yaml`` keeps it). Each vehicle's altitude rate in (14) gets
    K_r1 tanh(-b' r_i . s-bar / K_r1), r_i its formation offset (x, y) [m] and s-bar the low-passed
    (``share_tilt_filter_s``) slope s = sum_j (f_j - rho_j F) r_j / (F h) [-] (F the sum of the
    filtered force norms [N], h the payload's depth below the vehicles' mean [m]).
    Why: tilting the formation by s (vehicle i raised by r_i . s) shifts load to its raised side
    by f_i - rho_i F = rho_i F h r_i^T M^-1 s, M = sum_j rho_j r_j r_j^T, once the payload has
    moved to balance it; s is the tilt the share errors ask for, and the term closes a loop on it.
    (7)'s own term, sized for the stiff, payload-held stiffness S_i (``load_law``), meets this
    soft path with the small-signal gain K_r1 K_r2 k_w1 k_w2,i F h / m (m the largest eigenvalue of
    M): 0.3 1/s for four X500s holding 1.2 kg on 6 m cables (a time constant of 10-30 s), 0.4-0.9
    for 7-9 kg on X-Cells; b' = b less that, at least 0 (``objectives.tilt_gain_top_up``). A turn, a
    stop or a change of heading in wind turns the payload's apparent weight (its drag and the
    cables' change with the airspeed) by up to tens of degrees, and the formation must tilt with
    it. Issue 9's sweep (session 8, 200 samples): 170 -> 177 pass at b = 1 (ten light payloads
    hold their shares, three marginal samples fail); 172 at b = 2, 174 at 1.5. A faster tilt
    moves the payload at its swing frequency (1-1.4 rad/s): added without the top-up at b = 3,
    twelve samples of 5.6-9 kg lost their path accuracy or grew cable-force oscillations (three
    X-Cells with 8.3 kg on 10 m cables: 3.0 N at 1.3 rad/s), while light, drag-damped loads take
    it (``share_tilt_light_load_kg`` raises b for them)."""
    share_tilt_light_load_kg: float = 3.0
    """Loads lighter than this [kg] get b (``share_tilt_gain_1_s``) raised by this / m, m the
    mass the cables hold (the payload and a third of the cables: ``NsbController``'s
    ``load_mass_kg``), up to ``share_tilt_raise_max`` times (0: never raised). A light load's
    swing is damped by its and its cables' drag against little inertia, and takes a faster tilt
    than a heavy one, whose swing a fast tilt drives (b = 3 for all: 165 of issue 9's 200 samples,
    twelve of 5.6-9 kg failing). Session 8's sweep: 179 pass with 3 kg (1.0-3.0 kg loads at
    b = 1-3), 177 with none and with 5 kg up to 4x (two light eight-vehicle figure-eights then
    swing off their path); ``scenarios/paper_quadrotors.yaml`` (1.37 kg: b = 2.2) holds its shares
    within 3.9 pp in its windy lobes (8.5 pp at b = 1)."""
    share_tilt_raise_max: float = 3.0
    """Largest factor by which a light load raises b (``share_tilt_light_load_kg``) [-]."""
    share_tilt_filter_s: float = 1.0
    """Time constant of each of the two first-order low-pass stages that the tilt slope s passes
    (``share_tilt_gain_1_s``) [s]: a tilt first stretches the raised cables with the payload
    still (the stiff S_i, ~50x the static tilt stiffness), so unfiltered the term would put ~50 b
    on the payload's bounce and web modes (10-25 rad/s). Two 1 s stages divide that by 100-600;
    one 1 s stage let six vehicles with 1.3 kg on 9 m cables limit-cycle at 5.5 N (b = 1).
    0.5 s: 178 of the 200 sweep samples pass instead of 177 at b = 1 alone, 179 either way with
    the light-load raise (``share_tilt_light_load_kg``)."""
    force_gain_1_n: float = 0.06
    """k_w,2 [1/N] of (7) with ``load_law: paper`` only. The Table I cables are stiff: on the
    testbed a vehicle 1 cm above the others takes ~3.3 N more (df_i/dz_i ~ 330 N/m), so the loop
    of (7) through the formation task has a small-signal gain of K_r1 K_r2 k_w1 k_w2 df_i/dz_i /
    rho_i, slowed by the vehicles' own vertical compliance under a changing load. What limits it
    is phase: the moving average delays by (window - 1) / 2 samples, and with the vehicles' lag
    the loop breaks into a ~1.3 Hz limit cycle; on the paper's scenario that starts near
    k_w2 = 0.1, so 0.06 keeps a gain margin of ~1.7 there, and less for smaller shares."""
    load_stiffness_n_m: float = 0.0
    """S_i, the estimate of d|f_i|/dz_i [N/m] with the payload held used by the scheduled (7),
    the same for every vehicle when > 0. 0 (default): the composition computes it per vehicle
    from the scenario's cables, payload and start geometry (``cables.load_stiffness``: 196 N/m on
    the paper's scenario); a controller built without that uses straight vertical Table I
    cables, k / (M + 1) = 250 N/m."""
    force_filter_window: int = 4
    """Moving-average length for the cable force norms [samples] (IV-A): 1/15 s at 60 Hz. The
    force norms of the testbed carry little noise at 60 Hz; a short window keeps the phase lag
    of the (7) loop small (see ``force_gain_1_n``)."""

    # --- Headings, task of (14)
    heading_gain_rad_s: float = 0.5
    """K_psi,1 [rad/s] (14)."""
    heading_gain_2_1_rad: float = 2.0
    """K_psi,2 [1/rad] (14)."""

    # --- Inter-vehicle distances, task 1 (15)
    distance_min_m: float = 2.5
    """d_min [m] (15): pairs closer in x-y must separate."""
    distance_band_m: float = 0.5
    """Width of task 1's blending band above d_min [m] (15). A pair's row of J_1 is weighted by
    w = u^2 (3 - 2 u), u = (d_min + band - d) / band clipped to [0, 1] (1 at and below d_min, 0
    from d_min + band), and its error is d_min + band - d: the pair separates past d_min in
    finite time and the row fades in continuously, so with the damped pseudo-inverse v_c is
    continuous in the distances (a row switched on at d_min makes the projector jump)."""
    distance_gain_1_s: float = 1.0
    """K_d (scalar times identity) [1/s] (15). Printed as K_d (d_ij - d_min), which attracts a
    close pair (paper-notes); here the task error is desired minus actual."""
    pinv_damping: float = 0.2
    """lambda of the damped least-squares pseudo-inverse of J_1, J^T (J J^T + lambda^2 I)^-1
    (12)-(15) [-, the unit of J_1's unit-vector rows]. It bounds task 1's amplification by
    1 / (2 lambda) = 2.5 (nearly collinear or coincident vehicles), and costs at most
    lambda^2 / (sigma^2 + lambda^2) of the task where sigma >= 1 (one or two separate pairs:
    sigma = sqrt(2)): <= 4 %. 0 gives the exact Moore-Penrose inverse, unbounded near
    singular configurations."""
    speed_limit_m_s: float = 6.0
    """Largest translational |v_c| of any vehicle [m/s] (13). Above it the whole fleet's v_c
    is scaled down by one factor, which keeps every vehicle's direction and the tasks' ratios
    (task 1's separation included). The defaults' bounded terms give at most ~5 m/s (module
    docstring) plus the payload swing term; the paper's run peaks near 3.5 m/s."""
    yaw_rate_limit_rad_s: float = 1.0
    """Largest |psi-dot| of v_c per vehicle [rad/s]; K_psi,1 (0.5) plus the path's turn rate
    stay below it on the paper's scenario."""
    coincident_distance_m: float = 1e-6
    """Below this x-y distance [m] the pair's gradient in J_d (4) falls back to the x axis."""

    # --- Obstacle avoidance (9)-(11)
    lidar_range_min_m: float = 7.0
    """D_min [m] (9): where a beam's magnitude D_k reaches 1; above the formation's own span (the
    5.7 m diagonal of the 4 m square). Closer readings count as ``near_return_weight``."""
    near_return_weight: float = 1.0
    """D_k of (9) for readings closer than D_min [-]. The paper gives 0: D_min hides the formation
    (footnote 1), and with it every obstacle within 7 m, so a vehicle beside a tower saw only
    what lay beyond the formation and was pushed toward the close one (issue 9's sweep: 12 of
    200 samples touched an obstacle, 5 of them hovering between two towers). The teammate filter
    (``teammate_filter_radius_m``) now drops the fleet's returns, so a close reading is an
    obstacle: 1 (default) counts it as at D_min, making D_k continuous and non-increasing in the
    range. Needs the filter: with ``teammate_filter_radius_m`` 0 keep 0."""
    lidar_range_max_m: float = 20.0
    """D_max [m] (9): readings farther are ignored (within the paper's 40 m LiDAR range)."""
    force_gain_lon: float = -0.01
    """k_lon [per beam] (9); negative so the force points away from the readings."""
    force_gain_lat: float = -0.01
    """k_lat [per beam] (9)."""
    force_gain_ver: float = -0.01
    """k_ver [per beam] (9)."""
    path_offset_gain_m: tuple[float, float, float] = (4.0, 4.0, 4.0)
    """Diagonal of K_xi,1 [m] (10): largest shift of the path reference per axis. Laterally it
    must exceed half the formation's width plus a rotor radius (2 + 0.8 m for the 4 m square) for
    a detour past a thin obstacle on the path; vertically, the payload hangs ~5.5 m below the
    vehicles, so the path must rise by the obstacle's height above the path plus a margin."""
    path_offset_force_gain: tuple[float, float, float] = (3.0, 3.0, 10.0)
    """Diagonal of K_xi,2 [per unit force] (10). The vertical force is small: vehicles over an
    obstacle see only its surface beyond D_min, a few beams at -20..-30 deg elevation (|F_ver|
    ~0.05-0.2 with k_ver = -0.01 over a wall 4-6 m below); 10 makes the offset ~2.5-4 m then.
    Laterally a 1.5 m tower ~5 m beside the formation gives |F_lat| ~0.5-0.8."""
    teammate_filter_radius_m: float = 1.5
    """Returns within this distance [m] of another vehicle's position or of the payload are the
    fleet itself and dropped before (9) (``avoidance.teammate_returns``): a formation wider than
    D_min (8 vehicles on a 5 m polygon span 13 m) otherwise pushes its own vehicles apart and the
    path aside. The LiDAR sees a vehicle as a 0.8 m sphere; 0.7 m more covers the scan's age (up to
    one controller period) and the state's error. 0: every return counts (the paper's D_min
    alone)."""
    force_hold_s: float = 5.0
    """Hold of each fictitious-force component after the scan that set it, released linearly to 0
    over this time [s] (IV-E leaves it open; ``avoidance.ForceHold``); 0: until the next scan.
    Readings below D_min are ignored, so right over or beside an obstacle the force fades; 5 s
    covers a ~5-10 m crossing at the reduced speed."""
    flex_gain_m: float = 0.2
    """K_xi_r (scalar times I_2) [m per unit force] (11)."""
    speed_reduction_max: float = 0.5
    """Largest fraction of nu* removed by a frontal fictitious force (IV-E, optional use of F_lon
    suggested by the paper; 0: off) [-]. Slowing down gives the formation time to climb or step
    aside before it reaches the obstacle."""
    speed_reduction_force_scale: float = 1.0
    """Scale of the mean frontal force in that reduction [per unit force]."""

    def __post_init__(self) -> None:
        positive = (
            "rate_hz",
            "speed_max_m_s",
            "speed_gain_1",
            "speed_gain_2_1_m",
            "end_slowdown_distance_m",
            "tracker_window_m",
            "tracker_step_m",
            "heading_rate_step_m",
            "formation_gain_m_s",
            "formation_gain_2_1_m",
            "altitude_gain_m",
            "force_gain_1_n",
            "heading_gain_rad_s",
            "heading_gain_2_1_rad",
            "distance_min_m",
            "distance_gain_1_s",
            "distance_band_m",
            "speed_limit_m_s",
            "yaw_rate_limit_rad_s",
            "share_loop_gain_1_s",
            "coincident_distance_m",
            "lidar_range_max_m",
            "speed_reduction_force_scale",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"ControllerParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("path_gain_m_s", "path_gain_2_1_m", "path_offset_gain_m", "path_offset_force_gain"):
            value = getattr(self, name)
            if len(value) != 3 or min(value) < 0.0:
                raise ValueError(f"ControllerParams.{name} must be 3 values >= 0, got {value}")
        if not isinstance(self.force_filter_window, int) or self.force_filter_window < 1:
            raise ValueError(
                f"ControllerParams.force_filter_window must be an int >= 1, got {self.force_filter_window}"
            )
        if not 0.0 <= self.lidar_range_min_m < self.lidar_range_max_m:
            raise ValueError(
                "ControllerParams.lidar_range_min_m must be in [0, lidar_range_max_m), got "
                f"{self.lidar_range_min_m} with lidar_range_max_m {self.lidar_range_max_m}"
            )
        if self.tracker_step_m > self.tracker_window_m:
            raise ValueError("ControllerParams.tracker_step_m must not exceed tracker_window_m")
        if self.swing_rate_gain not in (-1.0, 0.0, 1.0):
            raise ValueError(
                f"ControllerParams.swing_rate_gain must be -1, 0 or 1, got {self.swing_rate_gain}"
            )
        if not 0.0 <= self.speed_reduction_max <= 1.0:
            raise ValueError(
                f"ControllerParams.speed_reduction_max must be in [0, 1], got {self.speed_reduction_max}"
            )
        if self.force_hold_s < 0.0:
            raise ValueError(f"ControllerParams.force_hold_s must be >= 0, got {self.force_hold_s}")
        if self.end_slowdown_profile not in END_SLOWDOWN_PROFILES:
            raise ValueError(
                f"ControllerParams.end_slowdown_profile must be one of {END_SLOWDOWN_PROFILES}, "
                f"got {self.end_slowdown_profile!r}"
            )
        if self.load_law not in LOAD_LAWS:
            raise ValueError(f"ControllerParams.load_law must be one of {LOAD_LAWS}, got {self.load_law!r}")
        for name in ("pinv_damping", "load_stiffness_n_m"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"ControllerParams.{name} must be >= 0, got {getattr(self, name)}")
        if not self.swing_damping_gain_1_s >= 0.0:
            raise ValueError(
                f"ControllerParams.swing_damping_gain_1_s must be >= 0, got {self.swing_damping_gain_1_s}"
            )
        for name in (
            "path_integral_gain_1_s2",
            "path_integral_limit_m_s",
            "swing_rate_filter_s",
            "share_tilt_gain_1_s",
            "share_tilt_filter_s",
            "share_tilt_light_load_kg",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"ControllerParams.{name} must be >= 0, got {getattr(self, name)}")
        if not self.swing_washout_s > 0.0:
            raise ValueError(f"ControllerParams.swing_washout_s must be > 0, got {self.swing_washout_s}")
        if not self.turn_acceleration_max_m_s2 >= 0.0:
            raise ValueError(
                "ControllerParams.turn_acceleration_max_m_s2 must be >= 0, got "
                f"{self.turn_acceleration_max_m_s2}"
            )
        if not self.turn_lookahead_m >= 0.0:
            raise ValueError(f"ControllerParams.turn_lookahead_m must be >= 0, got {self.turn_lookahead_m}")
        if not self.share_tilt_raise_max >= 1.0:
            raise ValueError(
                f"ControllerParams.share_tilt_raise_max must be >= 1, got {self.share_tilt_raise_max}"
            )
        if not self.share_loop_bounce_fraction >= 0.0:
            raise ValueError(
                "ControllerParams.share_loop_bounce_fraction must be >= 0, got "
                f"{self.share_loop_bounce_fraction}"
            )
        if not self.share_loop_gain_max_1_s >= self.share_loop_gain_1_s:
            raise ValueError(
                "ControllerParams.share_loop_gain_max_1_s must be >= share_loop_gain_1_s, got "
                f"{self.share_loop_gain_max_1_s} < {self.share_loop_gain_1_s}"
            )
        if not 0.0 <= self.near_return_weight <= 1.0:
            raise ValueError(
                f"ControllerParams.near_return_weight must be in [0, 1], got {self.near_return_weight}"
            )
        if self.teammate_filter_radius_m < 0.0:
            raise ValueError(
                f"ControllerParams.teammate_filter_radius_m must be >= 0, got {self.teammate_filter_radius_m}"
            )
        if self.flex_gain_m < 0.0:
            raise ValueError(f"ControllerParams.flex_gain_m must be >= 0, got {self.flex_gain_m}")
