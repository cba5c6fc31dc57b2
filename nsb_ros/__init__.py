"""ROS 2 tools of nsb_transport: process launcher, lockstep protocol, recorder node, replay."""
