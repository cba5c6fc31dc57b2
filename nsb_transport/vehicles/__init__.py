"""vehicles: the X-Cell .60 helicopter model (parameters, numba kernel, trim)."""

from nsb_transport.vehicles.trim import Trim, forward_trim, hover_trim
from nsb_transport.vehicles.xcell60_params import XCellKernel, XCellParams

__all__ = ["Trim", "XCellKernel", "XCellParams", "forward_trim", "hover_trim"]
