"""The vehicle interface: what the testbed, the composition and the scenario loader need of a
vehicle kind, so that none of them names one.

A kind lives in its own folder ``vehicles/<name>/`` (parameters, dynamics kernel and its plain
form, hover trim, observation, adaptation stage and its kernel, message mapping, ``loop_kernel``
for the fused loop, ``kind.py`` with its ``KIND``) and is registered with one line in
``vehicles/registry.py``. A fleet is a sequence of ``vehicles.fleet.Vehicle``: a kind and its
parameters.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from nsb_transport.vehicles.adaptation import VehicleAdapter, VehicleState


class VehicleKind(ABC):
    """One vehicle kind.

    name: its ``vehicles.type`` in a scenario, and the ``kind`` of its messages. loop_kernel:
    the module of its part of the fused loop (``vehicles/xcell60/loop_kernel.py`` states the
    contract). state_size, command_size: lengths of its kernel state and actuator commands;
    command_names: what each command is, with its unit (``messages.COMMAND_NAMES``, the order
    of ``ActuatorCommand.command``). params_type, adaptation_params_type: the
    frozen dataclasses of its model and its adaptation stage; params_section,
    adaptation_section: the scenario sections that set them; fixed_params: model fields a
    scenario cannot set, and why.
    """

    name: str
    loop_kernel: str
    command_names: tuple[str, ...]
    state_size: int
    command_size: int
    params_type: type
    adaptation_params_type: type
    params_section: str
    adaptation_section: str
    fixed_params: dict[str, str]

    @abstractmethod
    def kernel_params(self, params: Any) -> NamedTuple:
        """The float-only NamedTuple of ``params`` that its kernels take."""

    @abstractmethod
    def joint_offset_m(self, params: Any) -> float:
        """Distance [m] of the cable joint below the c.g. on the body z axis."""

    @abstractmethod
    def hover(
        self, params: Any, position_enu: np.ndarray, yaw_enu_rad: float, load_force_enu: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(kernel state (state_size,), commands (command_size,)) of a hover trim with the c.g.
        at ``position_enu`` [m], heading ``yaw_enu_rad`` [rad] and the cable force
        ``load_force_enu`` (3,) [N] on the joint, all ENU. RuntimeError if it cannot hover."""

    @abstractmethod
    def adapter(
        self, adaptation: Any, params: Any, yaw_enu_rad: float, load_force_enu: np.ndarray
    ) -> FusedAdapter:
        """Its adaptation stage, the feed-forward the hover trim under ``yaw_enu_rad`` [rad] and
        ``load_force_enu`` (3,) [N, ENU]."""

    @abstractmethod
    def thrust_need_and_usable_n(self, params: Any, load_n: float) -> tuple[float, float]:
        """(thrust to hover with ``load_n`` [N] hanging, thrust it may use for that) [N]: the
        scenario loader's check that a fleet can carry its payload."""

    @abstractmethod
    def flapping_rad(self, states: np.ndarray) -> np.ndarray:
        """(m, 2) rotor flapping a1, b1 [rad] of kernel states (m, >= state_size) for the state
        message (``messages``); zeros for a kind without a flapping rotor."""

    @abstractmethod
    def vehicle_state(self, state: np.ndarray) -> VehicleState:
        """``VehicleState`` of one kernel state (what its adaptation stage reads)."""


@runtime_checkable
class FusedAdapter(VehicleAdapter, Protocol):
    """An adaptation stage whose arithmetic is its kind's ``loop_kernel.adaptation_update`` on
    the flat arrays ``memory`` and ``constants``: the fused loop runs it inside the physics.
    kind: the name of that kind."""

    kind: str
    memory: np.ndarray
    constants: np.ndarray
