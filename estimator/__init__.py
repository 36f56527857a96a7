"""The seed paper's LTR estimator (numpy only; no PyBullet): observer after Richier et al.
2011, roll and pitch models, prediction, parameter maps over the implement position."""

from .ltr import Estimate, LTREstimator, MeasurementError
from .params import ParamMaps, ParameterFileError, VehicleParams

__all__ = ["Estimate", "LTREstimator", "MeasurementError", "ParamMaps", "ParameterFileError",
           "VehicleParams"]
