"""nsb_transport: null-space-based cooperative payload transport with several rotorcraft.

The library is ROS-free; the ROS 2 nodes in ``sim_node``, ``controller_node`` and
``adaptation_node`` are thin wrappers over it.
"""

__version__ = "0.1.0"
