# Lockstep marker of the node graph (nsb_ros.lockstep): the simulator publishes one at each
# period the formation controller runs (60 Hz), after that period's sensor messages, and a last
# one with final set when the run ends. The adaptation nodes do not take it: they know the
# controller schedule and answer each state (the barrier is the state / ActuatorCommand pair).

std_msgs/Header header              # stamp: sim time t_k at the start of the period; frame_id: world
string run_id                       # the run that sent it: a node of another run stops on it

uint64 tick                         # k: adaptation periods since the start of the run
bool controller_due                 # the formation controller runs at t_k (true but on the final
                                    # tick): every adaptation node waits for its cmd_vel of t_k
bool has_scans                      # LiDAR scans have been taken (at or before t_k)
builtin_interfaces/Time scan_stamp  # stamp of the newest LiDAR scans: the controller waits for
                                    # the clouds of that stamp when it has not consumed them
bool final                          # the run has ended: no answer expected, nodes may exit
