# State of one vehicle of any kind (vehicles.type of the scenario) for the high-rate topics (500 Hz
# and more), where nav_msgs/Odometry with its two 6x6 covariances would cost about four times the
# bytes. The rigid-body fields mean the same for every kind; the rotor fields say per kind.

std_msgs/Header header              # stamp: sim time; frame_id: world (ENU)
string run_id                       # the run that sent it: a node of another run stops on it
string kind                         # vehicle kind: "xcell60" (X-Cell .60 helicopter), "quadrotor"

geometry_msgs/Point position        # body origin (c.g.), world ENU [m]
geometry_msgs/Vector3 velocity      # body-origin velocity, world ENU [m/s]
geometry_msgs/Quaternion orientation  # rotation body FLU -> world ENU (unit quaternion)
geometry_msgs/Vector3 body_rates    # angular velocity in body FLU axes [rad/s]
float64 rotor_speed_rad_s           # the speed the adaptation stage reads [rad/s]: xcell60 the
                                    # main rotor's Omega, quadrotor the mean of its four rotors
float64 flap_a1_rad                 # xcell60: longitudinal tip-path-plane flap a1, > 0 aft [rad];
                                    # 0 for a kind whose rotors do not flap (quadrotor)
float64 flap_b1_rad                 # xcell60: lateral tip-path-plane flap b1, > 0 right [rad]; 0 else
# The Z-Y-X Euler angles of the same attitude as the adaptation stage reads them
# (nsb_transport.vehicles.adaptation.VehicleState, nsb_transport.frames.euler_flu_enu), computed by
# the model from its own attitude: carried so that a node gets the very numbers of the embedded
# loop (recomputing them from the quaternion differs in the last bits).
float64 roll_rad                    # roll of the FLU body in ENU, > 0 lowers the right side [rad]
float64 pitch_rad                   # pitch about the left-pointing body y axis, > 0 nose down [rad]
float64 yaw_rad                     # heading from +x (east), counter-clockwise [rad]
