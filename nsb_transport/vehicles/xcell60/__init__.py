"""vehicles.xcell60: the X-Cell .60 helicopter kind (parameters, numba kernel, hover trim,
observation, adaptation stage and its kernel, message mapping, fused-loop part, ``kind.KIND``)."""

from nsb_transport.vehicles.xcell60.params import XCellKernel, XCellParams
from nsb_transport.vehicles.xcell60.trim import Trim, forward_trim, hover_trim

__all__ = ["Trim", "XCellKernel", "XCellParams", "forward_trim", "hover_trim"]
