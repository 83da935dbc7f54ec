"""A plan moved rigidly to a manway placed elsewhere on the tray (another centre or yaw).

The transition problem is written in the manway's frame, and nothing in it depends on where the
manway is: the trays are flat and level, gravity is vertical, and the column's wall is not part
of it. A plan for one manway is therefore a plan for any manway of the same size and tray
spacing, moved by the planar rigid motion (rotation about z, translation in x, y) that takes the
first manway's frame onto the second's. :func:`place_plan` applies that motion:

- q: the free flyer's pose is premultiplied by the motion; joint positions do not change;
- v, a: unchanged (the free flyer's velocity and acceleration are in the base frame);
- tau: unchanged; forces: rotated (they are world-frame vectors);
- metadata: the geometry's ``manway_center_m`` and ``manway_yaw_rad`` become the new ones, and
  ``placed_from`` records the old ones.

A manway of another size, or trays at another spacing, needs a new plan
(:func:`~.problem.plan_transition`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin

from manway.errors import GeometryError
from manway.geometry import Manway
from manway.transition.plan_file import TransitionPlan
from manway.transition.poses import TransitionGeometry

__all__ = ["place_plan"]

_SIZE_TOLERANCE_M = 1e-9


def _frame(manway: Manway) -> pin.SE3:
    """The manway's frame in the world (on the upper tray's top, z = 0)."""
    rotation = pin.utils.rpyToMatrix(0.0, 0.0, manway.yaw)
    return pin.SE3(rotation, np.array([*manway.center, 0.0]))


def _move_configurations(q: np.ndarray, motion: pin.SE3) -> np.ndarray:
    out = q.copy()
    for k in range(q.shape[0]):
        out[k, :7] = pin.SE3ToXYZQUAT(motion * pin.XYZQUATToSE3(q[k, :7]))
    return out


def place_plan(plan: TransitionPlan, manway: Manway) -> TransitionPlan:
    """``plan`` for ``manway`` (same size as the plan's, any centre and yaw).

    Raises:
        GeometryError: the manway's size differs from the plan's.
    """
    geometry = TransitionGeometry.from_dict(plan.metadata["geometry"])
    old = geometry.manway
    if (
        abs(old.size_x - manway.size_x) > _SIZE_TOLERANCE_M
        or abs(old.size_y - manway.size_y) > _SIZE_TOLERANCE_M
    ):
        raise GeometryError(
            f"the plan is for a {old.size_x} x {old.size_y} m manway, not "
            f"{manway.size_x} x {manway.size_y} m: solve a new plan for it"
        )
    motion = _frame(manway) * _frame(old).inverse()
    rotation = motion.rotation
    moved = replace(geometry, manway=replace(old, center=manway.center, yaw=manway.yaw))
    metadata = dict(plan.metadata)
    metadata["geometry"] = moved.as_dict()
    metadata["placed_from"] = {
        "manway_center_m": list(old.center),
        "manway_yaw_rad": old.yaw,
        "yaw_change_rad": math.remainder(manway.yaw - old.yaw, 2.0 * math.pi),
    }
    return replace(
        plan,
        q=_move_configurations(plan.q, motion),
        forces=plan.forces @ rotation.T,
        knot_q=_move_configurations(plan.knot_q, motion),
        knot_forces=plan.knot_forces @ rotation.T,
        metadata=metadata,
    )
