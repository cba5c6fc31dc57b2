# Four helicopters hold the payload over one point while the desired load shares change from
# even to 0.4 / 0.2 / 0.2 / 0.2 at t = 30 s (a 5 s ramp): vehicle 0 should end up carrying
# 40 % of the load, by flying lower than the others ((7) of the paper). Keys: scenarios/README.md.
name: hover_unequal_load
duration: 90.0                 # s (a hover has no path end to run to)

vehicles:
  count: 4
  yaw: 0                       # deg, all facing east (+x)

formation:
  side: 4.0
  orientation: 45              # deg

rho:
  shares: even
  changes:
    - at: 30.0                 # s
      ramp: 5.0                # s
      shares: [0.4, 0.2, 0.2, 0.2]

path:
  type: hover
  point: [0.0, 0.0, 10.0]      # m, ENU: where the payload is held
  heading: 0                   # deg
