"""vehicles: the vehicle interface (``kind``, ``adaptation``), the registry of kinds
(``registry``), a fleet's vehicles (``fleet``) and one folder per kind (``xcell60``,
``quadrotor``); the rigid body they share (``rigid_body_kernel``)."""

from nsb_transport.vehicles.fleet import Vehicle
from nsb_transport.vehicles.kind import VehicleKind
from nsb_transport.vehicles.registry import KIND_MODULES, vehicle_kind

__all__ = ["KIND_MODULES", "Vehicle", "VehicleKind", "vehicle_kind"]
