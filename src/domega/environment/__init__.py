"""Environment maps bound to partitions: radiance R, irradiance R^Delta (seed Eq. 12), I/O."""

from .envmap import LUMINANCE_WEIGHTS, EnvironmentMap
from .readings import MODELS, Quadrature, Reading, quadrature, read

__all__ = ["LUMINANCE_WEIGHTS", "MODELS", "EnvironmentMap", "Quadrature", "Reading", "quadrature", "read"]
