# Compact state of one helicopter for high-rate topics (500 Hz and more), where nav_msgs/Odometry
# with its two 6x6 covariances would cost 4.6 times the bytes (724 against 156).

std_msgs/Header header              # stamp: sim time; frame_id: world (ENU)

geometry_msgs/Point position        # body origin, world ENU [m]
geometry_msgs/Vector3 velocity      # body-origin velocity, world ENU [m/s]
geometry_msgs/Quaternion orientation  # rotation body FLU -> world ENU (unit quaternion)
geometry_msgs/Vector3 body_rates    # angular velocity in body FLU axes [rad/s]
float64 rotor_speed_rad_s           # main-rotor speed Omega [rad/s]
float64 flap_a1_rad                 # longitudinal tip-path-plane flap a1, > 0 tilted aft [rad]
float64 flap_b1_rad                 # lateral tip-path-plane flap b1, > 0 tilted right [rad]
# The Z-Y-X Euler angles of the same attitude as the adaptation stage reads them
# (nsb_transport.control.adaptation.VehicleState), computed by the model from its own attitude:
# carried so that a node gets the very numbers of the embedded loop (recomputing them from the
# quaternion differs in the last bits). Zero where a writer leaves them out (embedded bags).
float64 roll_rad                    # roll of the FLU body in ENU, > 0 lowers the right side [rad]
float64 pitch_rad                   # pitch about the left-pointing body y axis, > 0 nose down [rad]
float64 yaw_rad                     # heading from +x (east), counter-clockwise [rad]
