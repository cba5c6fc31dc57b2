# Status of the null-space-based formation controller, one message per controller step (60 Hz).
# Per-vehicle arrays have one entry per vehicle, vehicle 1 first.

std_msgs/Header header             # stamp: sim time; frame_id: world (ENU)
string run_id                       # the run that sent it: a node of another run stops on it

float64 path_error_m               # payload distance to its closest path point xi*(s) [m]
float64[] formation_error_m        # |formation position error| of each vehicle [m]
float64 s_m                        # arc length of the path reference point [m]
float64 nu_m_s                     # path speed ds/dt commanded along the path [m/s]
float64[] load_share               # measured share f_i / sum_j f_j of each vehicle [-]
float64[] load_share_target        # desired share rho_i of each vehicle [-]
uint32[] active_pairs              # vehicle pairs with an active collision-avoidance task,
                                   # flattened [i0, j0, i1, j1, ...], vehicles numbered from 1
float64 min_distance_m             # smallest distance between two vehicles [m]
uint32[] obstacle_active_vehicles  # vehicles (from 1) with an active obstacle-avoidance task
float64 min_obstacle_distance_m    # smallest LiDAR range to an obstacle over all vehicles [m]
