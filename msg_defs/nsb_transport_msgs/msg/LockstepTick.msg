# Lockstep barrier of the node graph (nsb_ros.lockstep): the simulator publishes one per
# adaptation period, after that period's sensor messages, and advances only when every
# adaptation node has answered it with a ServoCommand of the same stamp.

std_msgs/Header header              # stamp: sim time t_k at the start of the period; frame_id: world

uint64 tick                         # k: adaptation periods since the start of the run
bool controller_due                 # the formation controller runs at t_k: every adaptation node
                                    # waits for its cmd_vel stamped t_k before answering
bool has_scans                      # LiDAR scans have been taken (at or before t_k)
builtin_interfaces/Time scan_stamp  # stamp of the newest LiDAR scans: the controller waits for
                                    # the clouds of that stamp when it has not consumed them
bool final                          # the run has ended: no answer expected, nodes may exit
