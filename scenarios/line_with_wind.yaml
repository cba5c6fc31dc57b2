# Three helicopters carry a 3 kg payload 150 m along a gently climbing straight line. A 5 m/s
# crosswind from the north blows from t = 20 s to 50 s with a gust on top of it, and the
# triangle widens from 4 m to 5 m sides at t = 30 s. Keys: scenarios/README.md.
name: line_with_wind
duration: end_of_path

vehicles:
  count: 3
  yaw: path

formation:
  side: 4.0                    # m; orientation defaults to 60 deg (an edge facing +x)
  changes:
    - at: 30.0                 # s
      ramp: 10.0               # s
      side: 5.0

payload:
  mass: 3.0

path:
  type: line
  start: [0.0, 0.0, 10.0]
  end: [150.0, 0.0, 15.0]
  nu_max: 2.0

obstacles:
  # A mast 12 m north of the line: no detour needed, but the LiDAR sees it.
  - cylinder:
      name: mast
      center: [80.0, 12.0]
      radius: 0.5
      height: 25.0

wind:
  velocity: [0.0, -5.0, 0.0]   # m/s, ENU: blowing toward the south
  start: 20.0
  end: 50.0
  gusts:
    - peak: [0.0, -3.0, 0.0]   # m/s at the gust's middle
      start: 35.0
      duration: 4.0
