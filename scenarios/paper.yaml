# Section VII of Salinas et al.: four X-Cell helicopters carry a 4.5 kg payload on 6 m cables
# along the upward figure-eight xi* = [r cos t, r sin 2t, r t/(2 pi) + 8], r = 60 m, in a 4 m
# square with equal load shares, past two obstacles, with an 8.5 m/s wind toward -x and -y from
# t = 150 s. Keys and units: scenarios/README.md.
name: paper
duration: end_of_path          # ~569 m at nu_max 2.5 m/s; stops when the payload reaches the end

vehicles:
  count: 4
  yaw: path                    # all along the path tangent at the start (+y, 90 deg)
  # No positions: the square is centred over the payload at the path start [60, 0, 8], the
  # helicopters' c.g. sqrt(6^2 - 2.83^2) + 0.2 = 5.49 m above it, the cables just taut.

formation:
  side: 4.0                    # m, a square
  orientation: 45              # deg: vertex 0 at +45 deg, so the edges lie along x and y

rho: [0.25, 0.25, 0.25, 0.25]

controller:
  # (7) as printed, with its fixed k_w2: on this scenario (4 vehicles, even shares) it has more
  # low-frequency gain than the default and keeps the shares within 5 pp in the windy lobes. The
  # default, "scheduled", is stable for any fleet and load but slower here (6.5 pp at 180 s).
  load_law: paper
  # (8) as printed: nu* does not slow for turns (the default caps the turns' centripetal
  # acceleration at 0.3 m/s^2; this path's r / 8 = 7.5 m lobes take 0.83 m/s^2 at 2.5 m/s).
  turn_acceleration_max_m_s2: 0.0
  # (14) as printed: no swing damping (it is for pendulum-like loads, two vehicles; here it
  # costs path accuracy: RMS outside the zones 0.38 m instead of 0.35 m, shares 2.8 pp not 4.3).
  swing_damping_gain_1_s: 0.0
  # (14) as printed: no integral of the path error (it removes the steady error of a turn; on
  # this path's alternating lobes it gives RMS outside the zones 0.357 m instead of 0.350 m).
  path_integral_gain_1_s2: 0.0
  # (14) as printed: h-dot unfiltered (the default low-passes it: light payloads on long cables).
  swing_rate_filter_s: 0.0
  # (7) as printed: no tilt term (the default tops (7)'s gain on the formation's tilt up to 1 1/s;
  # here (7)'s own is already close to it: shares 4.28 pp instead of 4.34, path RMS 0.348 m).
  share_tilt_gain_1_s: 0.0
  # Not in the paper: nu* slows linearly over the last 12 m, the stop its figures were measured
  # with (the default, a smooth stop over 36 m, is gentler on light payloads).
  end_slowdown_profile: linear
  end_slowdown_distance_m: 12.0

payload:
  mass: 4.5                    # kg
  edge: 0.25                   # m
  drag_coefficient: 1.05

cable:
  length: 6.0                  # m
  masses: 39                   # point masses per cable (40 links of 0.15 m)

path:
  type: figure_eight
  r: 60.0                      # m
  base_height: 8.0             # m
  nu_max: 2.5                  # m/s

obstacles:
  # First, passed by climbing: a 24 m wide, 4 m thick wall across the path at s ~ 100 m (about
  # 47 s in; the frontal fictitious force slows the formation down). The path runs through it at
  # z 19.6-20.0 m; its top at 21.5 m makes the payload climb about 2 m over it, far less than a
  # detour around its 12 m half-width.
  - box:
      name: wall
      center: [19.8, 37.3, 10.75]
      size: [24.0, 4.0, 21.5]
  # Second, harder: a 60 m tall tower of radius 1.5 m whose surface is 1.0 m left (west) of the
  # path at s ~ 275 m (about 128 s in). Too tall to climb over; the vehicles on the west side of
  # the square would hit it, so the formation must detour east.
  - cylinder:
      name: tower
      center: [-62.3, -9.8]
      radius: 1.5
      height: 60.0

wind:
  toward: [-1.0, -1.0, 0.0]
  speed: 8.5                   # m/s
  start: 150.0                 # s

record:
  states_hz: 50
  viewer_hz: 20
  scans_hz: 10
  markers_hz: 5
