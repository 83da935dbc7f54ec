"""Kinematic roll-outs for the gait tests: the robot tracks every reference exactly.

Not a test module: the measured state and feet of tick k are the reference of tick k - 1.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from manway.locomotion import Command, GaitReference, LegGeometry, Locomotion
from manway.robot.names import FEET
from manway.types import RobotState

STANDING_HEIGHT = 0.2686


def standing_feet() -> np.ndarray:
    """Foot centres (4, 3) of the robot standing at the origin, world, m."""
    g = LegGeometry()
    return np.array([[*g.neutral_xy_trunk(f), g.foot_radius_m] for f in FEET])


def standing_state() -> RobotState:
    q = np.zeros(24)
    q[2], q[6] = STANDING_HEIGHT, 1.0
    return RobotState(q=q, v=np.zeros(23), t=0.0)


def tracked_state(ref: GaitReference) -> RobotState:
    """The state of a robot whose base is exactly at the reference (joints left at zero)."""
    q, v = np.zeros(24), np.zeros(23)
    q[0:3], q[3:7] = ref.base_position_world, ref.base_quaternion_xyzw
    v[0:3] = ref.base_rotation.T @ ref.base_velocity_world
    v[5] = ref.base_yaw_rate
    return RobotState(q=q, v=v, t=ref.t)


def rollout(
    locomotion: Locomotion,
    command: Command | Callable[[float], Command],
    h_gait: float | Callable[[float], float],
    duration_s: float,
    dt: float = 2e-3,
) -> list[GaitReference]:
    """References at t = 0, dt, ..., duration_s; command and h_gait may depend on time."""
    state, feet = standing_state(), standing_feet()
    refs = []
    for k in range(int(round(duration_s / dt)) + 1):
        t = k * dt
        cmd = command(t) if callable(command) else command
        h = h_gait(t) if callable(h_gait) else h_gait
        ref = locomotion.step(t, cmd, state, feet, h)
        refs.append(ref)
        state, feet = tracked_state(ref), ref.foot_position_world.copy()
    return refs


def rollout_on_ground(
    locomotion: Locomotion,
    command: Command,
    duration_s: float,
    ground_offset_m: np.ndarray,
    h_gait: float = 1.0,
    dt: float = 1e-3,
    offset_from_s: float = 0.01,
    tolerance_m: float = 1e-3,
) -> tuple[list[GaitReference], np.ndarray, np.ndarray]:
    """A roll-out on ground that is ``ground_offset_m`` (4,) above the flat ground under each
    foot from ``offset_from_s`` on (the robot stands on flat ground before).

    The feet track their references but stop on their ground; a foot is detected in contact
    when its centre is within ``tolerance_m`` of standing on it, and that is the gaits' contact
    input. Returns the references and the measured feet (n, 4, 3) and contacts (n, 4) fed in.
    """
    radius = LegGeometry().foot_radius_m
    state, feet = standing_state(), standing_feet()
    refs, measured, detected = [], [], []
    for k in range(int(round(duration_s / dt)) + 1):
        t = k * dt
        ground = radius + (ground_offset_m if t >= offset_from_s else np.zeros(4))
        feet[:, 2] = np.maximum(feet[:, 2], ground)
        contact = feet[:, 2] <= ground + tolerance_m
        ref = locomotion.step(t, command, state, feet, h_gait, contact)
        refs.append(ref)
        measured.append(feet.copy())
        detected.append(contact)
        state, feet = tracked_state(ref), ref.foot_position_world.copy()
    return refs, np.array(measured), np.array(detected)
