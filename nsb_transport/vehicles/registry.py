"""The vehicle kinds: one line each, its scenario name and the module of its ``KIND``
(``vehicles.kind.VehicleKind``). The order is the fused loop's (``sim.fused``)."""

from __future__ import annotations

import importlib
from functools import cache

from nsb_transport.vehicles.kind import VehicleKind

KIND_MODULES: dict[str, str] = {
    "xcell60": "nsb_transport.vehicles.xcell60.kind",
    "quadrotor": "nsb_transport.vehicles.quadrotor.kind",
}


@cache
def vehicle_kind(name: str) -> VehicleKind:
    """The registered kind ``name``; ValueError naming the kinds there are otherwise."""
    if name not in KIND_MODULES:
        raise ValueError(f"unknown vehicle type {name!r}: one of {', '.join(KIND_MODULES)}")
    kind = importlib.import_module(KIND_MODULES[name]).KIND
    if kind.name != name:
        raise RuntimeError(f"{KIND_MODULES[name]} registers {kind.name!r}, not {name!r}")
    return kind
