"""vehicles.quadrotor: the X500 quadrotor kind (parameters, numba kernel and its plain form,
hover trim, adaptation stage)."""

from nsb_transport.vehicles.quadrotor.params import QuadrotorKernel, QuadrotorParams
from nsb_transport.vehicles.quadrotor.trim import QuadrotorTrim, hover_trim

__all__ = ["QuadrotorKernel", "QuadrotorParams", "QuadrotorTrim", "hover_trim"]
