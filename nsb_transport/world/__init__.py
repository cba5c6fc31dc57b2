"""World: ground plane, obstacles (axis-aligned boxes, vertical cylinders), clearance and
collision queries, all in the ENU world frame [m]."""

from nsb_transport.world.obstacles import Box, Cylinder, World

__all__ = ["Box", "Cylinder", "World"]
