"""Start and end poses of a transition, derived from the manway geometry (d_w, d_h, d_L).

Everything is placed in the *manway frame*: origin at the manway's centre on the upper tray's top
surface, x along the manway's ``size_x`` side (d_w, the walking direction), y along ``size_y``
(d_h), z up. The near edge is at x = -d_w/2, the far edge at x = +d_w/2, the lower tray's top at
z = -d_L. World coordinates follow from the manway's centre and yaw.

The two poses of a transition (the paper's Q_0 and Q_T):

- *upper*: standing on the upper tray facing the manway, front feet ``front_gap_m`` before the
  near edge, rear feet ``upper_stance_m`` behind them (a gathered stance: with the A1's hips
  0.361 m apart and a leg reach of 0.36 m, the rear hips must get over the hole while the rear
  feet still stand on the tray), arm stowed.
- *lower*: standing on the lower tray under the hole, front feet ``lower_front_m`` past the near
  edge, rear feet ``lower_stance_m`` behind them, arm in the low pose :data:`ARM_LOW_Q` (the
  stowed arm makes the robot 0.48 m tall, more than the 0.438 m under the upper tray).

``down`` goes upper -> lower, ``up`` lower -> upper. Feet are placed at a half-width
``foot_half_width_m`` from the centre line and the legs solved by inverse kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from manway.errors import ConfigError, GeometryError
from manway.geometry import Manway
from manway.robot import RobotModel
from manway.robot.description import ARM_LOW_Q, STANDING_ARM_Q, STANDING_LEG_Q
from manway.robot.names import ARM_JOINTS
from manway.validation import finite, finite_array, positive
from manway.world import ColumnConfig

__all__ = [
    "ARM_LOW_Q",
    "PoseConfig",
    "TransitionGeometry",
    "contact_radii",
    "standing_pose",
    "transition_poses",
]


@dataclass(frozen=True)
class TransitionGeometry:
    """The manway and the two trays the transition connects.

    Attributes:
        manway: the hole in the upper tray (size_x = d_w, size_y = d_h).
        spacing_m: d_L, upper tray top to lower tray top, m.
        thickness_m: plate thickness, m.
        upper_z_m: world height of the upper tray's top surface, m.
        tray_above: another tray lies ``spacing_m`` above the upper one (the upper tray is not
            the column's top). The transition treats it as a solid plate: it never reaches
            into that tray's own manway, wherever it is, so one plan serves every placement.
    """

    manway: Manway = field(default_factory=Manway)
    spacing_m: float = 0.458
    thickness_m: float = 0.02
    upper_z_m: float = 0.0
    tray_above: bool = False

    def __post_init__(self) -> None:
        for name in ("spacing_m", "thickness_m"):
            try:
                positive(f"geometry.{name}", getattr(self, name))
            except ConfigError as exc:
                raise GeometryError(str(exc)) from None
        if self.thickness_m >= self.spacing_m:
            raise GeometryError(
                f"geometry.thickness_m={self.thickness_m} must be smaller than "
                f"spacing_m={self.spacing_m}"
            )
        if not isinstance(self.tray_above, bool):
            raise GeometryError(
                f"geometry.tray_above must be true or false. Got {self.tray_above!r}"
            )

    @classmethod
    def from_column(cls, column: ColumnConfig, tray: int = 0) -> TransitionGeometry:
        """The manway of tray ``tray``, the tray below it and, below the top, the one above."""
        if not 0 <= tray < len(column.trays) - 1:
            raise GeometryError(f"tray must be in 0..{len(column.trays) - 2}. Got {tray!r}")
        manway = column.trays[tray].manway
        if manway is None:
            raise GeometryError(f"column.trays[{tray}] has no manway to climb through")
        return cls(
            manway=manway,
            spacing_m=column.spacing_m,
            thickness_m=column.thickness_m,
            upper_z_m=column.tray_top_z(tray),
            tray_above=tray > 0,
        )

    @property
    def d_w(self) -> float:
        return self.manway.size_x

    @property
    def d_h(self) -> float:
        return self.manway.size_y

    @property
    def near_x(self) -> float:
        """Near edge, manway frame, m."""
        return -0.5 * self.manway.size_x

    @property
    def far_x(self) -> float:
        """Far edge, manway frame, m."""
        return 0.5 * self.manway.size_x

    @property
    def lower_z(self) -> float:
        """Lower tray's top, manway frame, m."""
        return -self.spacing_m

    def tray_index(self) -> int:
        """The upper tray's index in a column whose top tray is at z = 0.

        Raises:
            GeometryError: ``upper_z_m`` is not a whole number of spacings below 0, or
                ``tray_above`` disagrees with it.
        """
        above = -self.upper_z_m / self.spacing_m
        k = round(above)
        if abs(above - k) > 1e-9 or k < 0 or self.tray_above != (k > 0):
            raise GeometryError(
                f"an upper tray at z={self.upper_z_m} m"
                f"{' under another tray' if self.tray_above else ' at the top'} is no tray of "
                f"a column whose top is at 0 and whose trays are {self.spacing_m} m apart"
            )
        return k

    @property
    def ceiling_z(self) -> float | None:
        """The underside of the tray above, manway frame, m (None at the column's top)."""
        return self.spacing_m - self.thickness_m if self.tray_above else None

    def world_rotation(self) -> np.ndarray:
        """R (3x3): manway frame -> world."""
        c, s = math.cos(self.manway.yaw), math.sin(self.manway.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def world_origin(self) -> np.ndarray:
        """Manway-frame origin in the world, m."""
        cx, cy = self.manway.center
        return np.array([cx, cy, self.upper_z_m])

    def to_world(self, p_local: np.ndarray) -> np.ndarray:
        """(..., 3) manway-frame points in the world frame."""
        return self.world_origin() + np.asarray(p_local, dtype=float) @ self.world_rotation().T

    def to_local(self, p_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points in the manway frame."""
        return (np.asarray(p_world, dtype=float) - self.world_origin()) @ self.world_rotation()

    def as_dict(self) -> dict:
        """The geometry as plain numbers (the plan file's ``geometry``)."""
        return {
            "manway_center_m": list(self.manway.center),
            "d_w_m": self.d_w,
            "d_h_m": self.d_h,
            "manway_yaw_rad": self.manway.yaw,
            "d_L_m": self.spacing_m,
            "thickness_m": self.thickness_m,
            "upper_z_m": self.upper_z_m,
            "tray_above": self.tray_above,
        }

    @classmethod
    def from_dict(cls, values: dict) -> TransitionGeometry:
        """Inverse of :meth:`as_dict`."""
        try:
            manway = Manway(
                center=tuple(values["manway_center_m"]),
                size_x=values["d_w_m"],
                size_y=values["d_h_m"],
                yaw=values["manway_yaw_rad"],
            )
            return cls(
                manway=manway,
                spacing_m=values["d_L_m"],
                thickness_m=values["thickness_m"],
                upper_z_m=values["upper_z_m"],
                tray_above=values["tray_above"],
            )
        except KeyError as err:
            raise GeometryError(f"geometry dict lacks {err.args[0]!r}: {values!r}") from None


@dataclass(frozen=True)
class PoseConfig:
    """Where the feet and the trunk are at the two ends of a transition (manway frame, m, rad).

    front_gap_m: upper pose, near edge to the front foot-sphere centres.
    upper_stance_m: upper pose, front to rear feet along x.
    upper_height_m: upper pose, trunk origin above the upper tray.
    lower_front_m: lower pose, near edge to the front feet along +x.
    lower_stance_m: lower pose, front to rear feet along x.
    lower_height_m: lower pose, trunk origin above the lower tray.
    foot_half_width_m: |y| of every foot.
    upper_arm_q / lower_arm_q: arm joints (ARM_JOINTS order) in the two poses.
    """

    front_gap_m: float = 0.05
    upper_stance_m: float = 0.22
    upper_height_m: float = 0.25
    lower_front_m: float = 0.16
    lower_stance_m: float = 0.30
    lower_height_m: float = 0.25
    foot_half_width_m: float = 0.131
    upper_arm_q: tuple[float, ...] = STANDING_ARM_Q
    lower_arm_q: tuple[float, ...] = ARM_LOW_Q

    def __post_init__(self) -> None:
        for name in (
            "front_gap_m",
            "upper_stance_m",
            "upper_height_m",
            "lower_stance_m",
            "lower_height_m",
            "foot_half_width_m",
        ):
            positive(f"poses.{name}", getattr(self, name))
        finite("poses.lower_front_m", self.lower_front_m)
        for name in ("upper_arm_q", "lower_arm_q"):
            finite_array(f"poses.{name}", getattr(self, name), (len(ARM_JOINTS),))


def contact_radii(mjcf_path: Path | str) -> tuple[float, float]:
    """(foot sphere radius, roller ball radius), m, from the MJCF's ``FR_foot`` and ``roller``
    geoms."""
    mj = mujoco.MjModel.from_xml_path(str(mjcf_path))
    return float(mj.geom("FR_foot").size[0]), float(mj.geom("roller").size[0])


def _leg_ik(robot: RobotModel, q: np.ndarray, leg: int, target: np.ndarray) -> np.ndarray:
    """q with leg ``leg``'s three joints moved so its foot site is at ``target`` (world)."""
    model, data = robot.model, robot.data
    frame = robot.foot_frames[leg]
    iq = robot.actuated_q_index[3 * leg : 3 * leg + 3]
    iv = robot.actuated_v_index[3 * leg : 3 * leg + 3]
    lo, hi = (
        robot.limits.q_lower[3 * leg : 3 * leg + 3],
        robot.limits.q_upper[3 * leg : 3 * leg + 3],
    )
    q = q.copy()
    for _ in range(100):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        err = target - data.oMf[frame].translation
        if np.linalg.norm(err) < 1e-10:
            break
        jac = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)[:3, iv]
        step = np.linalg.solve(jac.T @ jac + 1e-8 * np.eye(3), jac.T @ err)
        q[iq] = np.clip(q[iq] + step, lo, hi)
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    miss = np.linalg.norm(target - data.oMf[frame].translation)
    if miss > 1e-6:
        raise GeometryError(
            f"leg {robot.feet[leg]} cannot reach {np.round(target, 4).tolist()} from the trunk at "
            f"{np.round(q[:3], 4).tolist()} (misses by {miss:.4f} m): change the PoseConfig"
        )
    return q


def standing_pose(
    robot: RobotModel,
    geometry: TransitionGeometry,
    front_x: float,
    stance: float,
    surface_z: float,
    height: float,
    half_width: float,
    arm_q: tuple[float, ...],
    foot_radius: float,
) -> np.ndarray:
    """Pinocchio q standing level, facing the manway frame's +x, on the surface z = surface_z.

    Front feet at manway-frame x = front_x, rear feet at front_x - stance, |y| = half_width,
    foot-sphere centres one radius above the surface; trunk origin midway between the feet in x,
    ``height`` above the surface.
    """
    q = robot.standing_q.copy()
    base_local = np.array([front_x - 0.5 * stance, 0.0, surface_z + height])
    q[0:3] = geometry.to_world(base_local)
    q[3:7] = pin.Quaternion(geometry.world_rotation()).coeffs()
    q[7:19] = np.tile(STANDING_LEG_Q, 4)
    q[robot.actuated_q_index[12:]] = arm_q
    for leg, name in enumerate(robot.feet):
        x = front_x if name in ("FR", "FL") else front_x - stance
        y = -half_width if name in ("FR", "RR") else half_width
        target = geometry.to_world(np.array([x, y, surface_z + foot_radius]))
        q = _leg_ik(robot, q, leg, target)
    return q


def transition_poses(
    direction: str, robot: RobotModel, geometry: TransitionGeometry, cfg: PoseConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(q_start, q_end) of a ``down`` or ``up`` transition (Pinocchio configurations)."""
    foot_r = contact_radii(robot.mjcf_path)[0]
    upper = standing_pose(
        robot,
        geometry,
        geometry.near_x - cfg.front_gap_m,
        cfg.upper_stance_m,
        0.0,
        cfg.upper_height_m,
        cfg.foot_half_width_m,
        cfg.upper_arm_q,
        foot_r,
    )
    lower = standing_pose(
        robot,
        geometry,
        geometry.near_x + cfg.lower_front_m,
        cfg.lower_stance_m,
        geometry.lower_z,
        cfg.lower_height_m,
        cfg.foot_half_width_m,
        cfg.lower_arm_q,
        foot_r,
    )
    if direction == "down":
        return upper, lower
    if direction == "up":
        return lower, upper
    raise ConfigError(f"direction must be 'down' or 'up'. Got {direction!r}")
