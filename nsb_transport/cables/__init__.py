"""Flexible cables and the shared point-mass payload (paper Section VI-B, Table I)."""

from nsb_transport.cables.cable import CableState, CableSystem, hanging_equilibrium
from nsb_transport.cables.cable_params import (
    AirGroundParams,
    CableKernelParams,
    CableParams,
    CableSystemParams,
    PayloadParams,
)

__all__ = [
    "AirGroundParams",
    "CableKernelParams",
    "CableParams",
    "CableState",
    "CableSystem",
    "CableSystemParams",
    "PayloadParams",
    "hanging_equilibrium",
]
