"""The controller's model: Pinocchio loaded from the one MJCF, with named frames and limits.

Limits are read from the same file: joint ranges (Pinocchio parses them), torque limits from the
actuators' force ranges and velocity limits from the ``velocity_limit`` custom numeric (MJCF has
no joint velocity limit attribute).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from manway.errors import ConfigError
from manway.robot.conventions import q_mj_to_pin
from manway.robot.description import MJCF_PATH
from manway.robot.names import ACTUATED_JOINTS, FEET, FOOT_SITES, ROLLER_SITES

__all__ = ["RobotModel"]


@dataclass(frozen=True)
class _Limits:
    q_lower: np.ndarray
    q_upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class RobotModel:
    """Pinocchio model + data of the A1 with roller arm.

    Attributes:
        model, data: Pinocchio objects (q in Pinocchio's order, see manway.robot.conventions).
        trunk_joint: the free flyer's joint id; its body (``model.inertias[trunk_joint]``) is
            the trunk with everything welded to it.
        foot_frames: frame ids of the foot sites, in FEET order (FR, FL, RR, RL).
        roller_frames: frame ids of the roller contact sites.
        actuated_joints: names of the 17 actuated joints, legs then arm.
        limits: actuated-joint position range, velocity limit and effort limit (SI units).
    """

    def __init__(self, mjcf_path: Path | str = MJCF_PATH) -> None:
        self.mjcf_path = Path(mjcf_path)
        if not self.mjcf_path.is_file():
            raise ConfigError(f"robot model {self.mjcf_path} not found")
        self.model: pin.Model = pin.buildModelFromMJCF(str(self.mjcf_path))
        self.data: pin.Data = self.model.createData()
        self.feet = FEET
        self.foot_frames = tuple(self._frame_id(name) for name in FOOT_SITES)
        self.roller_frames = tuple(self._frame_id(name) for name in ROLLER_SITES)
        self.actuated_joints = ACTUATED_JOINTS
        self.limits = self._read_limits()
        # Pinocchio's joint 0 is the universe; the MJCF's free joint comes first after it.
        if self.model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ConfigError(f"{self.mjcf_path}: the first joint is not the trunk's free joint")
        self.trunk_joint = 1
        ids = [self.model.getJointId(n) for n in ACTUATED_JOINTS]
        self.actuated_v_index = np.array([self.model.joints[i].idx_v for i in ids])
        self.actuated_q_index = np.array([self.model.joints[i].idx_q for i in ids])

    def _frame_id(self, name: str) -> int:
        # getFrameId returns nframes for a missing name; a stale MJCF must fail loudly here.
        if not self.model.existFrame(name):
            raise ConfigError(f"{self.mjcf_path} has no site {name!r}: regenerate the MJCF")
        return self.model.getFrameId(name)

    def _read_limits(self) -> _Limits:
        mj = mujoco.MjModel.from_xml_path(str(self.mjcf_path))
        effort = np.array([mj.actuator(n).forcerange[1] for n in ACTUATED_JOINTS])
        velocity = np.array(mj.numeric("velocity_limit").data)
        q_lower = np.array([mj.joint(n).range[0] for n in ACTUATED_JOINTS])
        q_upper = np.array([mj.joint(n).range[1] for n in ACTUATED_JOINTS])
        return _Limits(q_lower=q_lower, q_upper=q_upper, velocity=velocity, effort=effort)

    @cached_property
    def actuated_q_slots(self) -> slice | np.ndarray:
        """``actuated_q_index`` as a slice when it is one increasing run (the A1's joints follow
        the free flyer in order), else the index array itself: indexing by a slice costs less
        and takes a view, per tick."""
        return _as_slice(self.actuated_q_index)

    @cached_property
    def actuated_v_slots(self) -> slice | np.ndarray:
        """``actuated_v_index`` as a slice when it is one increasing run, else the array."""
        return _as_slice(self.actuated_v_index)

    @property
    def nq(self) -> int:
        """Size of q (Pinocchio: the base quaternion counts 4)."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Size of v (the base angular velocity counts 3)."""
        return int(self.model.nv)

    @cached_property
    def total_mass(self) -> float:
        """Total mass, kg."""
        return float(pin.computeTotalMass(self.model))

    @cached_property
    def standing_q(self) -> np.ndarray:
        """The MJCF's ``standing`` keyframe in Pinocchio order."""
        mj = mujoco.MjModel.from_xml_path(str(self.mjcf_path))
        return q_mj_to_pin(mj.key("standing").qpos.copy())

    def forward(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Kinematics (and velocities) and frame placements for q, v into ``self.data``."""
        if v is None:
            pin.forwardKinematics(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)

    def foot_positions(self, q: np.ndarray) -> np.ndarray:
        """World positions of the foot-sphere centres, (4, 3), FEET order.

        One kinematics pass at q into ``self.data``; of the frames only the feet are placed
        (the other ``data.oMf`` are left as they were: call :meth:`forward` for all of them).
        """
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q)
        place = pin.updateFramePlacement
        return np.array([place(model, data, f).translation for f in self.foot_frames])

    def frame_jacobian(self, q: np.ndarray, frame_id: int) -> np.ndarray:
        """(6, nv) Jacobian of a frame, LOCAL_WORLD_ALIGNED (linear rows first), Pinocchio v."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(
            self.model, self.data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as the equivalent slice if it is a run of consecutive increasing integers."""
    start = int(index[0])
    if np.array_equal(index, np.arange(start, start + len(index))):
        return slice(start, start + len(index))
    return index
