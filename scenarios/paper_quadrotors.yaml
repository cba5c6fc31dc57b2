# Section VII of Salinas et al. flown by quadrotors: four Holybro X500s (PX4's Gazebo model,
# nsb_transport/vehicles/quadrotor/params.py) carry a 1.2 kg payload on the paper's 6 m cables
# along its upward figure-eight xi* = [r cos t, r sin 2t, r t/(2 pi) + 8], r = 60 m, in a 4 m
# square with equal load shares, past the same two obstacles, in the same 8.5 m/s wind from
# t = 150 s. Only the vehicles and the payload change: the kinematic controller is the X-Cells',
# the adaptation stage the quadrotor's (the paper's claim that only that stage is vehicle-
# specific). Payload: 0.25 x (1.2 + 4 x 0.13 kg) = 0.43 kg per vehicle leaves the X500 a thrust
# margin of 1.40 (quadrotor-x500.md: 1.3 or more; the loader's check allows 1.5 kg at 1.36, but
# then the fleet saturates in the windy lobes: vehicles 2.46 m apart, 2.4 s inside d_min, cable
# forces 1.4 N peak to peak). The wind drags the paper's 1 cm cables hard: 15.5 N sideways
# against 17 N of weight, so the formation flies tilted by up to 42 deg, and each lobe turns that
# tilt with the airspeed. The tilt term of (7) follows it (its defaults; the 1.37 kg load is
# light, so b = 2.2 1/s): shares within 3.9 pp (12.2 pp without the term).
# Keys and units: scenarios/README.md.
name: paper_quadrotors
duration: end_of_path          # ~569 m at nu_max 2.5 m/s; stops when the payload reaches the end

vehicles:
  count: 4
  type: quadrotor
  yaw: path                    # all along the path tangent at the start (+y, 90 deg)
  # No positions: the square is centred over the payload at the path start [60, 0, 8], the
  # quadrotors' c.g. sqrt(6^2 - 2.83^2) + 0.1 = 5.39 m above it, the cables just taut.

formation:
  side: 4.0                    # m, a square
  orientation: 45              # deg: vertex 0 at +45 deg, so the edges lie along x and y

rho: [0.25, 0.25, 0.25, 0.25]

controller:
  # (8) as printed: nu* does not slow for turns (the default caps the turns' centripetal
  # acceleration at 0.3 m/s^2; this path's r / 8 = 7.5 m lobes take 0.83 m/s^2 at 2.5 m/s).
  turn_acceleration_max_m_s2: 0.0
  # (14) as printed: no swing damping (it is for pendulum-like loads, two vehicles; here it
  # costs path accuracy: RMS outside the zones 0.38 m instead of 0.35 m, shares 2.8 pp not 4.3).
  swing_damping_gain_1_s: 0.0
  # (14) as printed: no integral of the path error (it removes the steady error of a turn; on
  # this path's alternating lobes it gives RMS outside the zones 0.357 m instead of 0.350 m).
  path_integral_gain_1_s2: 0.0

payload:
  mass: 1.2                    # kg (the X-Cells' 4.5 kg is three times what four X500s lift)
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

lidar:
  # Another vehicle is a sphere of this radius for the LiDAR and the contact metric: the X500's
  # rotor tips are 0.246 + 0.127 m from its centre (arm and 10-inch propeller), rounded up.
  vehicle_radius_m: 0.4

record:
  states_hz: 50
  viewer_hz: 20
  scans_hz: 10
  markers_hz: 5
