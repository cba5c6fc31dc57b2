# A tiny family for tests and a first try: 2-3 vehicles on short lines, waypoint splines and hovers (10-20 s of
# sim time each), light wind, at most one obstacle well beside the path. Format:
# scenarios/sweeps/README.md.
name: smoke
seed: 7
samples: 4
base:
  vehicles: {count: 3}
  payload: {mass: 2.0}
  cable: {length: 5.0, masses: 10}
  path: {type: line, start: [0.0, 0.0, 10.0], end: [30.0, 0.0, 10.0]}
generate:
  fleet:
    count: {integer: [2, 3]}
    side: {uniform: [3.0, 4.0]}
  path:
    type: {choice: [line, waypoints, hover]}   # the short paths that fit 10-20 s
    length: {uniform: [20.0, 30.0]}
    height: {uniform: [8.0, 12.0]}
    heading: {uniform: [0.0, 360.0]}
    nu_max: 2.0
    climb: {uniform: [0.0, 2.0]}
    points: 3
    hover_duration: 12.0
  shares:
    ratio_max: {uniform: [1.0, 1.5]}
    change_probability: 0.5
    change_at: 5.0
    change_ramp: 2.0
  wind:
    speed: {uniform: [0.0, 4.0]}
    direction: {uniform: [0.0, 360.0]}
    onset: {uniform: [0.0, 10.0]}
  obstacles:
    count: {integer: [0, 1]}
    kind: {choice: [box, cylinder]}
    at: {uniform: [0.4, 0.8]}
    lateral: {choice: [-12.0, 12.0]}
    box_height: 6.0
    cylinder_height: 8.0
