# Actuator commands of one vehicle of any kind: its adaptation stage's output (500 Hz), held by
# the physics over one adaptation period. The length and meaning of command follow kind
# (nsb_transport.vehicles.<kind>.messages.COMMAND_NAMES):
#   xcell60 (5): collective_rad, lon_cyclic_rad, lat_cyclic_rad, tail_pitch_rad: blade pitches
#                [rad] with the model's (Gavrilets) signs, +lon_cyclic tilts the disc aft (nose
#                up), +lat_cyclic right (right roll); rotor_speed_ref_rad_s: the governor's
#                main-rotor speed set-point [rad/s]
#   quadrotor (4): motor_0, motor_1, motor_2, motor_3: normalised motor commands [-] in 0..1
#                (1: full thrust), the motors in the order of rotor_positions_frd_m
#                (nsb_transport/vehicles/quadrotor/params.py)

std_msgs/Header header    # stamp: sim time of the state it answers; frame_id: uav{i}/base_link
string run_id             # the run that sent it: a node of another run stops on it
string kind               # vehicle kind: "xcell60", "quadrotor"
float64[] command         # the kind's commands, in the order above
