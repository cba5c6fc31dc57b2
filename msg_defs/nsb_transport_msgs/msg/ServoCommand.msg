# Servo commands of one X-Cell .60 helicopter: the adaptation stage's output (500 Hz).
# Sign conventions are those of the model (Gavrilets): +lon_cyclic tilts the disc aft (nose up),
# +lat_cyclic tilts it right (right roll).

# Meaning of throttle_or_rotor_speed.
uint8 MODE_THROTTLE=0     # throttle setting delta_t, 0..1 (governor bypassed)
uint8 MODE_ROTOR_SPEED=1  # main-rotor speed reference Omega_c for the governor [rad/s]

std_msgs/Header header    # stamp: sim time; frame_id: uav{i}/base_link

float64 collective_rad    # main-rotor collective blade pitch delta_col [rad]
float64 lon_cyclic_rad    # longitudinal cyclic blade pitch delta_lon [rad]
float64 lat_cyclic_rad    # lateral cyclic blade pitch delta_lat [rad]
float64 tail_pitch_rad    # tail-rotor collective blade pitch delta_r [rad]
float64 throttle_or_rotor_speed  # throttle [-] or rotor speed reference [rad/s], see mode
uint8 mode                # MODE_THROTTLE or MODE_ROTOR_SPEED
