# Cable-force reading of one vehicle: the force its cable applies to it at the attachment point.

std_msgs/Header header           # stamp: sim time; frame_id: world (ENU)
string run_id                   # the run that sent it: a node of another run stops on it

geometry_msgs/Vector3 force_n    # cable force on the vehicle, world ENU [N]
float64 norm_n                   # |force_n|: the tension f_i the sensor reads [N]
float64 filtered_norm_n          # f_i after the load-sharing moving-average filter [N]
