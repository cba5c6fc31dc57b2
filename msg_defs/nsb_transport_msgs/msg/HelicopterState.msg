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
