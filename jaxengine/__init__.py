"""jaxengine: a differentiable, batched engine simulator with crank dynamics and sensors."""

import importlib.metadata
import sys as _sys

from . import (
    analysis as analysis,
    control as control,
    io as io,
    maps as maps,
    presets as presets,
    recording as recording,
    sensors as sensors,
    simulator as simulator,
)
from .control import simulate_closed_loop as simulate_closed_loop
from .physics import kinematics as kinematics
from .physics.combustion import Wiebe as Wiebe
from .physics.crank import modal_analysis as modal_analysis
from .simulator import *  # noqa: F403  (the core's public names, listed in its __all__)


# `import jaxengine.kinematics` keeps working: the module lives in `jaxengine.physics`.
_sys.modules[__name__ + ".kinematics"] = kinematics
__version__ = importlib.metadata.version("jaxengine")
