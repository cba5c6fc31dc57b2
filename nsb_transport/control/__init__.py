"""Null-space-based formation controller: task Jacobians, objectives, avoidance (Sections III-V)."""

from nsb_transport.control.controller import ControllerStatus, NsbController
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.control.objectives import Formation, LoadShares

__all__ = ["ControllerParams", "ControllerStatus", "Formation", "LoadShares", "NsbController"]
