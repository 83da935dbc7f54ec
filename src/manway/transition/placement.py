"""A plan moved rigidly to a manway placed elsewhere (another centre or yaw, another tray).

The transition problem is written in the manway's frame, and nothing in it depends on where the
manway is: the trays are flat and level, gravity is vertical, and the column's wall is not part
of it. A plan for one manway is therefore a plan for any manway of the same size and tray
spacing, moved by the planar rigid motion (rotation about z, translation in x, y) that takes the
first manway's frame onto the second's, and, for a manway in another tray, the vertical
translation between the two trays. :func:`place_plan` applies that motion:

- q: the free flyer's pose is premultiplied by the motion; joint positions do not change;
- v, a: unchanged (the free flyer's velocity and acceleration are in the base frame);
- tau: unchanged; forces: rotated (they are world-frame vectors);
- metadata: the geometry's ``manway_center_m``, ``manway_yaw_rad`` and ``upper_z_m`` become
  the new ones, and ``placed_from`` records the old ones.

A manway of another size, or trays at another spacing, needs a new plan
(:func:`~.problem.plan_transition`), and so does a tray with a tray above it when the plan was
made at the column's top (its arm and its body are not kept under a plate above:
``tray_above`` in the geometry says which it is).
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


def _frame(manway: Manway, upper_z_m: float) -> pin.SE3:
    """The manway's frame in the world (on its tray's top, at height ``upper_z_m``)."""
    rotation = pin.utils.rpyToMatrix(0.0, 0.0, manway.yaw)
    return pin.SE3(rotation, np.array([*manway.center, upper_z_m]))


def _move_configurations(q: np.ndarray, motion: pin.SE3) -> np.ndarray:
    out = q.copy()
    for k in range(q.shape[0]):
        out[k, :7] = pin.SE3ToXYZQUAT(motion * pin.XYZQUATToSE3(q[k, :7]))
    return out


def place_plan(
    plan: TransitionPlan, manway: Manway, upper_z_m: float | None = None
) -> TransitionPlan:
    """``plan`` for ``manway`` (same size as the plan's, any centre and yaw) in the tray whose
    top is at ``upper_z_m`` (world, m; None: the plan's own tray).

    Raises:
        GeometryError: the manway's size differs from the plan's, ``upper_z_m`` is not
            finite, or it is not a tray of the plan's kind (the column's top for a plan made
            there, a tray below it for a plan made under another tray).
    """
    geometry = TransitionGeometry.from_dict(plan.metadata["geometry"])
    z = geometry.upper_z_m if upper_z_m is None else upper_z_m
    if not math.isfinite(z):
        raise GeometryError(f"upper_z_m must be finite. Got {upper_z_m!r}")
    old = geometry.manway
    if (
        abs(old.size_x - manway.size_x) > _SIZE_TOLERANCE_M
        or abs(old.size_y - manway.size_y) > _SIZE_TOLERANCE_M
    ):
        raise GeometryError(
            f"the plan is for a {old.size_x} x {old.size_y} m manway, not "
            f"{manway.size_x} x {manway.size_y} m: solve a new plan for it"
        )
    motion = _frame(manway, z) * _frame(old, geometry.upper_z_m).inverse()
    rotation = motion.rotation
    moved = replace(
        geometry, manway=replace(old, center=manway.center, yaw=manway.yaw), upper_z_m=float(z)
    )
    # A plan made at the column's top keeps nothing under a tray above, and one made below
    # another tray starts or ends with the arm low: each stays on trays of its own kind.
    moved.tray_index()
    metadata = dict(plan.metadata)
    metadata["geometry"] = moved.as_dict()
    metadata["placed_from"] = {
        "manway_center_m": list(old.center),
        "manway_yaw_rad": old.yaw,
        "upper_z_m": geometry.upper_z_m,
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
