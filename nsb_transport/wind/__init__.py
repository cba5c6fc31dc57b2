"""Wind models: uniform air velocity fields in the ENU world frame."""

from nsb_transport.wind.wind import ConstantWind, DiscreteGust, NoWind, WindModel, WindSum, sample_wind

__all__ = ["ConstantWind", "DiscreteGust", "NoWind", "WindModel", "WindSum", "sample_wind"]
