"""Safety layer: CBF barriers, the CBF-QP safety filter, desired controllers, foothold re-planning.

See ``docs/safety.md`` for the mathematics and the assumptions.
"""

from manway.safety.barrier import (
    GAIT_ELLIPSE_AXES_M,
    PATH_ELLIPSE_AXES_M,
    Barrier,
    CircleBarrier,
    EllipseBarrier,
    paper_barriers,
)
from manway.safety.desired import SaturatedP, SaturatedPD, TangentialTieBreak, saturate
from manway.safety.filter import (
    FilterInfo,
    SafetyFilter,
    SafetyFilterParams,
    braking_command,
    cbf_constraint,
    project_halfspace_box,
)
from manway.safety.footholds import FootholdReplanner, ReplanBatch, ReplanInfo
from manway.safety.reduced_sim import Rollout, plot_reduced_scenario, simulate

__all__ = [
    "GAIT_ELLIPSE_AXES_M",
    "PATH_ELLIPSE_AXES_M",
    "Barrier",
    "CircleBarrier",
    "EllipseBarrier",
    "FilterInfo",
    "FootholdReplanner",
    "ReplanBatch",
    "ReplanInfo",
    "Rollout",
    "SafetyFilter",
    "SafetyFilterParams",
    "SaturatedP",
    "SaturatedPD",
    "TangentialTieBreak",
    "braking_command",
    "cbf_constraint",
    "paper_barriers",
    "plot_reduced_scenario",
    "project_halfspace_box",
    "saturate",
    "simulate",
]
