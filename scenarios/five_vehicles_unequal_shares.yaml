# Issue 9's load-sharing case: five helicopters hold a 7 kg payload on 7 m cables over one point
# while the desired shares change from even to 0.3 / 0.2 / 0.2 / 0.15 / 0.15 (t = 5-10 s). With
# (7) as printed (controller: {load_law: paper}) the cable forces fall into a ~1.7 Hz limit
# cycle of ~7 N peak to peak; the default scheduled law holds the shares without oscillation.
# Keys: scenarios/README.md.
name: five_vehicles_unequal_shares
duration: 60.0                 # s

vehicles:
  count: 5
  yaw: 0                       # deg

formation:
  side: 4.0                    # m, a regular pentagon

rho:
  shares: even
  changes:
    - at: 5.0                  # s
      ramp: 5.0                # s
      shares: [0.3, 0.2, 0.2, 0.15, 0.15]

payload:
  mass: 7.0                    # kg

cable:
  length: 7.0                  # m

path:
  type: hover
  point: [0.0, 0.0, 10.0]      # m, ENU
  heading: 0                   # deg
