"""What goes into a gait (the command Xi(H, vx, vy, wz)) and what comes out each tick.

Frames: ``_world`` is the world frame (z up); ``_body`` the trunk frame. A gait plans on flat
ground: the ground height is fixed when the gait starts (the foot centres' mean height minus the
foot radius) and every planned foothold has its foot centre one foot radius above it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from manway.errors import CommandError, ConfigError
from manway.geometry import ellipse_scale
from manway.locomotion.footholds import ReplanFn, TouchdownRecord
from manway.locomotion.leg_ik import LegGeometry, LegKinematics, a1_legs
from manway.robot.conventions import base_rotation, yaw_of
from manway.robot.description import ARM_POSES, STANDING_ARM_Q
from manway.robot.names import FEET
from manway.types import RobotState
from manway.validation import choice, finite

if TYPE_CHECKING:
    from manway.robot import RobotModel

__all__ = [
    "arm_pose_q",
    "Command",
    "as_contact",
    "as_foot_positions",
    "Gait",
    "GaitReference",
    "joint_targets",
    "measured_base",
    "yaw_rotation",
]


def _command_number(name: str, value: object) -> float:
    """:func:`manway.validation.finite` for a per-tick input: a bad one is a CommandError."""
    try:
        return finite(f"Command.{name}", value)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None


@dataclass(frozen=True)
class Command:
    """The gait's input Xi(H, vx, vy, wz).

    height: H, base height above the ground, m (> 0; the A1 stands at
        :data:`~manway.robot.facts.STANDING_HEIGHT_M`).
    vx, vy: desired base velocity in the body (yaw) frame, m/s.
    wz: desired yaw rate, rad/s.

    Raises:
        CommandError: a non-finite value or a height <= 0.
    """

    height: float
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0

    def __post_init__(self) -> None:
        for name in ("height", "vx", "vy", "wz"):
            object.__setattr__(self, name, _command_number(name, getattr(self, name)))
        if self.height <= 0.0:
            raise CommandError(f"Command.height must be > 0 m. Got {self.height!r}")

    @property
    def velocity_body(self) -> np.ndarray:
        """(vx, vy), m/s, body frame."""
        return np.array([self.vx, self.vy])

    def limited(
        self,
        max_speed_mps: float,
        max_yaw_rate_radps: float,
        height_range_m: tuple[float, float],
        max_lateral_speed_mps: float | None = None,
    ) -> Command:
        """This command with the planar speed scaled down (direction kept) into the limit, the
        yaw rate clipped to +-``max_yaw_rate_radps`` and the height clipped to
        ``height_range_m`` (min, max). The limit is the disc of radius ``max_speed_mps``, or,
        with ``max_lateral_speed_mps``, the body-frame ellipse of semi-axes ``max_speed_mps``
        (forward) and ``max_lateral_speed_mps`` (sideways)."""
        if max_lateral_speed_mps is None:
            speed = math.hypot(self.vx, self.vy)
            scale = 1.0 if speed <= max_speed_mps else max_speed_mps / speed
        else:
            scale = ellipse_scale(self.vx, self.vy, max_speed_mps, max_lateral_speed_mps)
        lo, hi = height_range_m
        if scale == 1.0 and abs(self.wz) <= max_yaw_rate_radps and lo <= self.height <= hi:
            return self  # within the limits (every tick, usually): no new, re-checked command
        return Command(
            height=min(max(self.height, lo), hi),
            vx=self.vx * scale,
            vy=self.vy * scale,
            wz=min(max(self.wz, -max_yaw_rate_radps), max_yaw_rate_radps),
        )


def yaw_rotation(yaw: float) -> np.ndarray:
    """(3, 3) rotation about z by ``yaw`` rad (body -> world)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _frozen(value: object, shape: tuple[int, ...], name: str, dtype: type = float) -> np.ndarray:
    array: np.ndarray = np.array(value, dtype=dtype)
    if array.shape != shape:
        raise CommandError(f"GaitReference.{name} must have shape {shape}. Got {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class GaitReference:
    """One tick of a gait's plan, consumed by the whole-body controller.

    t: time, s. gait: "trot" or "crawl". phase: the gait's phase name ("double_support",
    "swing_FR_RL", "swing_FL_RR" for the trot; "shift_<leg>", "swing_<leg>", "shift_stand",
    "stand" for the crawl).
    Base: desired position (3,), world, m (z = ground + H); yaw, rad (roll = pitch = 0);
    velocity (3,), world, m/s; yaw rate, rad/s; acceleration (3,), world, m/s^2; yaw
    acceleration, rad/s^2.
    Feet, rows in FEET order (FR, FL, RR, RL): in_contact (4,) planned contact; desired foot
    centre position (4, 3), m, velocity (4, 3), m/s, acceleration (4, 3), m/s^2, all world.
    touchdown_world: the planned (re-planned, when a re-planner is set) touchdown foot centre,
    (3,) world, m, of each swinging foot, keyed by FEET name.
    """

    t: float
    gait: str
    phase: str
    base_position_world: np.ndarray
    base_yaw: float
    base_velocity_world: np.ndarray
    base_yaw_rate: float
    base_acceleration_world: np.ndarray
    base_yaw_acceleration: float
    in_contact: np.ndarray
    foot_position_world: np.ndarray
    foot_velocity_world: np.ndarray
    foot_acceleration_world: np.ndarray
    touchdown_world: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("base_position_world", "base_velocity_world", "base_acceleration_world"):
            object.__setattr__(self, name, _frozen(getattr(self, name), (3,), name))
        for name in ("foot_position_world", "foot_velocity_world", "foot_acceleration_world"):
            object.__setattr__(self, name, _frozen(getattr(self, name), (4, 3), name))
        object.__setattr__(
            self, "in_contact", _frozen(self.in_contact, (4,), "in_contact", dtype=bool)
        )
        for name in ("base_yaw", "base_yaw_rate", "base_yaw_acceleration"):
            object.__setattr__(self, name, float(getattr(self, name)))
        touchdown = {
            foot: _frozen(p, (3,), f"touchdown_world[{foot!r}]")
            for foot, p in self.touchdown_world.items()
        }
        object.__setattr__(self, "touchdown_world", touchdown)

    @classmethod
    def owning(
        cls,
        t: float,
        gait: str,
        phase: str,
        base_position_world: np.ndarray,
        base_yaw: float,
        base_velocity_world: np.ndarray,
        base_yaw_rate: float,
        base_acceleration_world: np.ndarray,
        base_yaw_acceleration: float,
        in_contact: np.ndarray,
        foot_position_world: np.ndarray,
        foot_velocity_world: np.ndarray,
        foot_acceleration_world: np.ndarray,
        touchdown_world: dict[str, np.ndarray],
    ) -> GaitReference:
        """The gaits' own constructor, once per tick: the arrays are theirs alone, new this tick
        and of the right shapes and dtypes (float; in_contact bool; touchdown_world's already
        read-only), so they are made read-only in place instead of checked and copied."""
        reference = object.__new__(cls)
        arrays = (
            ("base_position_world", base_position_world),
            ("base_velocity_world", base_velocity_world),
            ("base_acceleration_world", base_acceleration_world),
            ("in_contact", in_contact),
            ("foot_position_world", foot_position_world),
            ("foot_velocity_world", foot_velocity_world),
            ("foot_acceleration_world", foot_acceleration_world),
        )
        for name, array in arrays:
            array.flags.writeable = False
            object.__setattr__(reference, name, array)
        for name, value in (
            ("t", t),
            ("gait", gait),
            ("phase", phase),
            ("base_yaw", float(base_yaw)),
            ("base_yaw_rate", float(base_yaw_rate)),
            ("base_yaw_acceleration", float(base_yaw_acceleration)),
            ("touchdown_world", touchdown_world),
        ):
            object.__setattr__(reference, name, value)
        return reference

    @property
    def all_in_contact(self) -> bool:
        """True if every foot is planned in contact (a safe instant to change gait)."""
        return all(self.in_contact.tolist())

    @property
    def at_rest(self) -> bool:
        """True if every foot is planned in contact and the base reference is still (no
        velocity, no yaw rate): the crawl between two steps or standing, a trot's start."""
        return (
            self.all_in_contact and not np.any(self.base_velocity_world) and not self.base_yaw_rate
        )

    @property
    def swing_feet(self) -> tuple[str, ...]:
        """Names of the feet in swing."""
        return tuple(foot for foot, c in zip(FEET, self.in_contact, strict=True) if not c)

    @property
    def base_rotation(self) -> np.ndarray:
        """(3, 3) desired base rotation, body -> world (yaw only)."""
        return yaw_rotation(self.base_yaw)

    @property
    def base_quaternion_xyzw(self) -> np.ndarray:
        """Desired base orientation as Pinocchio's quaternion (x, y, z, w)."""
        return np.array([0.0, 0.0, math.sin(0.5 * self.base_yaw), math.cos(0.5 * self.base_yaw)])

    @classmethod
    def standing(
        cls,
        t: float,
        gait: str,
        base_position_world: np.ndarray,
        base_yaw: float,
        foot_position_world: np.ndarray,
    ) -> GaitReference:
        """A reference at rest: the given poses, all feet in contact, every rate zero."""
        zeros3, zeros43 = np.zeros(3), np.zeros((4, 3))
        return cls(
            t=t,
            gait=gait,
            phase="standing",
            base_position_world=base_position_world,
            base_yaw=base_yaw,
            base_velocity_world=zeros3,
            base_yaw_rate=0.0,
            base_acceleration_world=zeros3,
            base_yaw_acceleration=0.0,
            in_contact=np.ones(4, dtype=bool),
            foot_position_world=foot_position_world,
            foot_velocity_world=zeros43,
            foot_acceleration_world=zeros43,
        )


class Gait(Protocol):
    """What :class:`manway.locomotion.Locomotion` needs from a gait."""

    name: str
    #: Hip points and foot radius the gait plans with.
    geometry: LegGeometry
    touchdowns: list[TouchdownRecord]
    #: The foothold re-planner applied to each planned touchdown (None: none).
    replan: ReplanFn | None

    def start(self, previous: GaitReference) -> None:
        """Take over from ``previous`` (all feet in contact) at time ``previous.t``."""
        ...

    def step(
        self,
        t: float,
        command: Command,
        state: RobotState,
        foot_positions_world: np.ndarray,
        contact: np.ndarray | None = None,
    ) -> GaitReference:
        """The reference at time t (s, non-decreasing between calls); ``contact``, the detected
        contacts ((4,) bool, FEET order), moves a touchdown to when the ground is found (None:
        the schedule's)."""
        ...


def as_foot_positions(value: object) -> np.ndarray:
    """``value`` as a finite (4, 3) array of foot centres (FEET order, world, m).

    Raises:
        CommandError: another shape or a non-finite entry.
    """
    feet = np.asarray(value, dtype=float)
    # On floats: numpy's reductions cost more than twelve tests.
    if feet.shape != (4, 3) or not all(map(math.isfinite, feet.ravel().tolist())):
        raise CommandError(
            f"foot_positions_world must be a finite (4, 3) array (FEET order, m). Got {value!r}"
        )
    return feet


def as_contact(value: object) -> np.ndarray | None:
    """``value`` as (4,) bool detected contacts (FEET order), or None for None.

    Raises:
        CommandError: another shape or dtype.
    """
    if value is None:
        return None
    contact = np.asarray(value)
    if contact.shape != (4,) or contact.dtype != np.bool_:
        raise CommandError(f"contact must be a (4,) bool array (FEET order). Got {value!r}")
    return contact


def measured_base(state: RobotState) -> tuple[np.ndarray, float, np.ndarray, float]:
    """Base position (3,) world (m), yaw (rad), linear velocity (3,) world (m/s) and yaw rate
    (world z, rad/s) of a measured :class:`RobotState` (Pinocchio convention)."""
    rot = base_rotation(state.q)
    yaw = yaw_of(state.q)
    velocity = rot @ state.v[0:3]
    yaw_rate = float((rot @ state.v[3:6])[2])
    return np.array(state.q[0:3], dtype=float), yaw, velocity, yaw_rate


def arm_pose_q(name: str, key: str = "arm_pose") -> tuple[float, ...]:
    """The arm's joint angles (ARM_JOINTS order) of a named walking pose of
    :data:`~manway.robot.description.ARM_POSES` ("stowed" or "low").

    Raises:
        ConfigError: another name (``key`` names the field in the message).
    """
    return ARM_POSES[choice(key, name, tuple(ARM_POSES))]


#: The arm's joint targets while walking by default: held at rest in its stowed pose.
_ARM_Q = [float(x) for x in STANDING_ARM_Q]
_ARM_V = [0.0] * len(_ARM_Q)


def joint_targets(
    reference: GaitReference,
    robot: RobotModel,
    legs: Mapping[str, LegKinematics] | None = None,
    arm_q: Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Desired q_d (nq,) and qd_d (nv,) in Pinocchio's order for a gait reference.

    The base part is the desired base pose and twist (q: position world, quaternion x y z w;
    v: linear velocity in the body frame, angular velocity in the body frame). Each leg's joints
    come from the analytic IK of its desired foot centre expressed in the desired trunk frame,
    p_body = R^T (p_foot - p_base), and its rates from the damped inverse Jacobian of the foot
    velocity relative to the moving trunk, R^T (v_foot - v_base - omega x (p_foot - p_base)).
    A foot out of reach gets the nearest in-range angles (:meth:`LegKinematics.ik_clamped`; use
    :meth:`LegKinematics.reachable` to check). The arm is held at rest at ``arm_q`` (ARM_JOINTS
    order; None: STANDING_ARM_Q, the stowed pose; :func:`arm_pose_q` gives a named pose's).
    """
    legs = legs if legs is not None else a1_legs()
    yaw, wz = reference.base_yaw, reference.base_yaw_rate
    c, s = math.cos(yaw), math.sin(yaw)
    bx, by, bz = reference.base_position_world.tolist()
    bvx, bvy, bvz = reference.base_velocity_world.tolist()
    q_d = np.zeros(robot.nq)
    qd_d = np.zeros(robot.nv)
    q_d[0:7] = (bx, by, bz, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
    # R = R_z(yaw), so R^T (x, y, z) = (c x + s y, -s x + c y, z), written out: on 3-vectors
    # numpy's call overhead costs more than the arithmetic.
    qd_d[0:3] = (c * bvx + s * bvy, -s * bvx + c * bvy, bvz)
    qd_d[5] = wz
    joint_q: list[float] = []
    joint_v: list[float] = []
    feet_v = reference.foot_velocity_world.tolist()
    for i, (px, py, pz) in enumerate(reference.foot_position_world.tolist()):
        rx, ry = px - bx, py - by
        # v_foot - v_base - omega x r with omega = (0, 0, wz).
        vx = feet_v[i][0] - bvx + wz * ry
        vy = feet_v[i][1] - bvy - wz * rx
        q1, q2, q3, v1, v2, v3 = legs[FEET[i]].targets(
            (c * rx + s * ry, -s * rx + c * ry, pz - bz),
            (c * vx + s * vy, -s * vx + c * vy, feet_v[i][2] - bvz),
        )
        joint_q += (q1, q2, q3)
        joint_v += (v1, v2, v3)
    q_d[robot.actuated_q_slots] = joint_q + (_ARM_Q if arm_q is None else list(arm_q))
    qd_d[robot.actuated_v_slots] = joint_v + _ARM_V
    return q_d, qd_d
