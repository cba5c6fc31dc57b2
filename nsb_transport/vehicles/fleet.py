"""One vehicle of a fleet: a registered kind and its model parameters (a fleet is a sequence of
them); above the registry, which loads the kinds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from nsb_transport.vehicles.kind import VehicleKind
from nsb_transport.vehicles.registry import vehicle_kind


@dataclass(frozen=True)
class Vehicle:
    """One vehicle of a fleet: its kind (a ``vehicles.registry`` name) and model parameters
    (None: the kind's defaults)."""

    kind: str = "xcell60"
    params: Any = None

    def __post_init__(self) -> None:
        kind = vehicle_kind(self.kind)
        if self.params is None:
            object.__setattr__(self, "params", kind.params_type())
        elif not isinstance(self.params, kind.params_type):
            raise TypeError(
                f"{self.kind} parameters must be {kind.params_type.__name__}, got {self.params!r}"
            )

    @property
    def spec(self) -> VehicleKind:
        """Its ``VehicleKind``."""
        return vehicle_kind(self.kind)
