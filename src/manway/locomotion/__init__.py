"""Gaits for the A1: trot and quasi-static crawl, Raibert footholds, swing curves, leg IK, and the
h_gait selector that switches between them (see docs/locomotion.md).

Per tick, :class:`Locomotion` turns the command Xi(H, vx, vy, wz), the measured state and the
foot positions into a :class:`GaitReference` (desired base and feet, contact plan);
:func:`joint_targets` turns that into q_d, qd_d for the whole-body controller.
"""

from manway.locomotion.crawl import CRAWL_ORDER, Crawl, CrawlConfig
from manway.locomotion.footholds import (
    RaibertConfig,
    ReplanFn,
    TouchdownRecord,
    predict_base_xy,
    raibert_foothold,
)
from manway.locomotion.leg_ik import LegGeometry, LegKinematics, UnreachableError, a1_legs
from manway.locomotion.reference import (
    Command,
    Gait,
    GaitReference,
    arm_pose_q,
    joint_targets,
)
from manway.locomotion.selector import (
    GAITS,
    GaitDecision,
    GaitSelector,
    Locomotion,
    SelectorConfig,
)
from manway.locomotion.swing import Quintic, SwingTrajectory, min_jerk
from manway.locomotion.touchdown import TouchdownConfig, search_down
from manway.locomotion.trot import TROT_PAIRS, Trot, TrotConfig

__all__ = [
    "arm_pose_q",
    "CRAWL_ORDER",
    "GAITS",
    "TROT_PAIRS",
    "Command",
    "Crawl",
    "CrawlConfig",
    "Gait",
    "GaitDecision",
    "GaitReference",
    "GaitSelector",
    "LegGeometry",
    "LegKinematics",
    "Locomotion",
    "Quintic",
    "RaibertConfig",
    "ReplanFn",
    "SelectorConfig",
    "SwingTrajectory",
    "TouchdownConfig",
    "TouchdownRecord",
    "Trot",
    "TrotConfig",
    "UnreachableError",
    "a1_legs",
    "joint_targets",
    "min_jerk",
    "predict_base_xy",
    "raibert_foothold",
    "search_down",
]
