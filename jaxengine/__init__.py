"""jaxengine: a differentiable, batched engine simulator with crank dynamics and sensors."""

import importlib.metadata

from . import analysis as analysis, kinematics as kinematics, sensors as sensors
from ._operating_point import OperatingPoint as OperatingPoint


__version__ = importlib.metadata.version("jaxengine")
