# Robustness of the whole stack beyond the paper's scenario (issue 9): 2-8 helicopters, 1-10 kg
# payloads (the loader rejects loads beyond the fleet's thrust margin, and the sample is drawn
# again), 3-10 m cables, load shares with max/min up to 2.5 that may change in flight, wind up to
# 10 m/s from any direction with its onset anywhere in the run and gusts, 0-3 boxes and cylinders
# near the path, every path type. Paths of 100-220 m (figure-eights of r = 26-32 m) at 1.5-2.5 m/s:
# 60-150 s of sim time a sample. Run: nsb-transport sweep scenarios/sweeps/robustness.yaml
# Format: scenarios/sweeps/README.md.
name: robustness
seed: 2026
samples: 200
max_attempts: 50
base:
  vehicles: {count: 4}
  path: {type: line, start: [0.0, 0.0, 10.0], end: [100.0, 0.0, 10.0]}
generate:
  fleet:
    count: {integer: [2, 8]}
    side: {uniform: [3.0, 5.0]}                 # m, regular polygon
    # No position_jitter: with explicit positions the loader hangs the payload as low as the
    # cables allow, and for 6-8 vehicles the testbed's hanging equilibrium then failed to converge
    # (3 of the first 200 samples).
  path:
    type: {choice: [figure_eight, line, circle, helix, waypoints, hover]}
    length: {uniform: [100.0, 220.0]}           # m (circle: one lap)
    figure_eight_r: {uniform: [26.0, 32.0]}     # m: 247-304 m, turns of r / 8 >= 3.2 m
    height: {uniform: [8.0, 15.0]}              # m, payload start height
    heading: {uniform: [0.0, 360.0]}            # deg
    nu_max: {uniform: [1.5, 2.5]}               # m/s
    climb: {uniform: [0.0, 8.0]}                # m: line end above its start, helix per turn
    radius: {uniform: [15.0, 30.0]}             # m, helix
    points: {integer: [3, 5]}                   # waypoints
    turn: 60.0                                  # deg, largest heading change at a waypoint
    rise: 3.0                                   # m, largest height change per leg
    hover_duration: {uniform: [45.0, 100.0]}    # s
  shares:
    ratio_max: {uniform: [1.0, 2.5]}
    change_probability: 0.5
    change_at: {uniform: [15.0, 90.0]}          # s
    change_ramp: {uniform: [0.0, 10.0]}         # s
  wind:
    speed: {uniform: [0.0, 10.0]}               # m/s
    direction: {uniform: [0.0, 360.0]}          # deg, where the air goes
    onset: {uniform: [0.0, 120.0]}              # s
    gust_count: {integer: [0, 2]}
    gust_peak: {uniform: [0.0, 4.0]}            # m/s
    gust_direction: {uniform: [0.0, 360.0]}     # deg
    gust_start: {uniform: [0.0, 120.0]}         # s
    gust_duration: {uniform: [2.0, 8.0]}        # s
  obstacles:
    count: {integer: [0, 3]}
    kind: {choice: [box, cylinder]}
    at: {uniform: [0.25, 0.85]}                 # fraction of the path length
    lateral: {choice: [-1.0, 1.0]}              # the side of the path (sign)
    # Near face 3 m inside to 6 m outside the band the fleet sweeps: a detour of up to 3 m, within
    # the 4 m the path offset (10) can give (K_xi,1); nearer obstacles are not passable by design.
    gap: {uniform: [-3.0, 6.0]}                 # m
    box_length: {uniform: [2.0, 8.0]}           # m (x)
    box_width: {uniform: [2.0, 8.0]}            # m (y)
    box_height: {uniform: [5.0, 25.0]}          # m
    cylinder_radius: {uniform: [0.5, 3.0]}      # m
    cylinder_height: {uniform: [5.0, 30.0]}     # m
parameters:
  payload.mass: {uniform: [1.0, 10.0]}          # kg
  cable.length: {uniform: [3.0, 10.0]}          # m
