"""ROS 2 wrapper (see the node-graph issue); kept empty until then."""
