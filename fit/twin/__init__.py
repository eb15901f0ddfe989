"""A twin of a real engine: `identify_engine` fits the simulator to bench recordings."""

from .identify import identify_engine as identify_engine
from .objective import (
    RecordTargets as RecordTargets,
    SimSettings as SimSettings,
    record_targets as record_targets,
    ripple as ripple,
    simulate_twin as simulate_twin,
    twin_forward as twin_forward,
    twin_residual as twin_residual,
)
from .parameters import (
    OWN as OWN,
    SHARED as SHARED,
    TwinBounds as TwinBounds,
    apply_shared as apply_shared,
    shared_guess as shared_guess,
)
from .report import (
    EXTRA_SCORES as EXTRA_SCORES,
    SCORE_NAMES as SCORE_NAMES,
    TARGETS as TARGETS,
    TwinFit as TwinFit,
    score_records as score_records,
)
from .runs import effective_inertia as effective_inertia, rundown_friction as rundown_friction
from .tdc import shift_angle as shift_angle, tdc_groups as tdc_groups
from .twin_toml import save_twin as save_twin, twin_toml as twin_toml
