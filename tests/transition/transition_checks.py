"""Physical checks of a TransitionPlan, shared by the shipped-plan and convergence tests."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from manway.robot import RobotModel
from manway.robot.facts import FOOT_RADIUS_M, ROLLER_RADIUS_M
from manway.robot.names import CONTACT_POINTS, ROLLER
from manway.transition import TransitionConfig, TransitionGeometry, support_margins
from manway.transition.clearance import mujoco_collisions
from manway.world import ColumnConfig


def check_limits(plan, robot: RobotModel) -> None:
    """Joint ranges, velocities and torques on every 1 ms sample."""
    lim = robot.limits
    joints = plan.q[:, robot.actuated_q_index]
    assert np.all(joints >= lim.q_lower - 1e-9) and np.all(joints <= lim.q_upper + 1e-9)
    assert np.max(np.abs(plan.v[:, robot.actuated_v_index]) / lim.velocity) <= 1.0
    assert np.max(np.abs(plan.tau) / lim.effort) <= 1.0
    assert np.max(np.abs(plan.knot_tau) / lim.effort) <= 1.0


def check_contact_forces(plan, config: TransitionConfig) -> None:
    """Friction cones of the feet (``config.mu_plan``), normal-only roller, the least normal
    forces in stance (``config``'s), zero force off contact."""
    mu, min_foot_n = config.mu_plan, config.min_foot_force_n
    min_roller_n = config.min_roller_force_n
    for forces, active in ((plan.forces, plan.active), (plan.knot_forces, plan.knot_active)):
        feet, on = forces[:, :4], active[:, :4]
        tangential = np.hypot(feet[..., 0], feet[..., 1])
        assert np.all(tangential[on] <= mu * feet[..., 2][on] + 1e-5)
        assert np.all(feet[..., 2][on] >= min_foot_n - 1e-5)
        assert np.all(forces[~active] == 0.0)
        j = CONTACT_POINTS.index(ROLLER)
        roller = forces[:, j]
        assert np.all(np.abs(roller[:, :2]) <= 1e-9)
        assert np.all(roller[:, 2] >= 0.0)
        assert np.all(roller[active[:, j], 2] >= min_roller_n - 1e-5)


def check_support(plan, robot: RobotModel, margin: float) -> None:
    """CoM at least ``margin`` inside the support polygon on every knot."""
    geometry = TransitionGeometry.from_dict(plan.metadata["geometry"])
    margins = support_margins(robot, geometry, plan.knot_q, plan.knot_active)
    assert margins.min() >= margin - 1e-6


def check_rest_and_knots(plan, q_start: np.ndarray, q_end: np.ndarray, model) -> None:
    """Starts and ends at the given poses at rest; the spline meets the knots."""
    np.testing.assert_allclose(pin.difference(model, plan.q[0], q_start), 0.0, atol=1e-9)
    np.testing.assert_allclose(pin.difference(model, plan.q[-1], q_end), 0.0, atol=1e-9)
    np.testing.assert_allclose(plan.v[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(plan.v[-1], 0.0, atol=1e-9)
    step = int(round((plan.knot_t[1] - plan.knot_t[0]) / plan.dt))
    for qk, qs in zip(plan.knot_q, plan.q[::step], strict=True):
        assert np.max(np.abs(pin.difference(model, qk, qs))) < 2e-3


def check_dynamics(plan, robot: RobotModel) -> None:
    """At every knot, Pinocchio's RNEA with the plan's contact forces gives the plan's torques
    and zero force on the floating base (an independent check of the optimiser's model)."""
    model, data = robot.model, robot.model.createData()
    frames = tuple(robot.foot_frames) + tuple(robot.roller_frames)
    radii = [FOOT_RADIUS_M] * 4 + [ROLLER_RADIUS_M]
    for k in range(len(plan.knot_t) - 1):
        q, v, a = plan.knot_q[k], plan.knot_v[k], plan.knot_a[k]
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pin.Force.Zero())
        for f_id, r, f in zip(frames, radii, plan.knot_forces[k], strict=True):
            joint = model.frames[f_id].parentJoint
            point = data.oMf[f_id].translation - np.array([0.0, 0.0, r])
            fext[joint] = fext[joint] + data.oMi[joint].actInv(pin.Force(f, np.cross(point, f)))
        tau = pin.rnea(model, data, q, v, a, fext)
        assert np.max(np.abs(tau[:6])) < 1e-3
        np.testing.assert_allclose(tau[6:], plan.knot_tau[k], atol=1e-3)


def check_held_contacts(plan, robot: RobotModel) -> None:
    """A held contact point does not move between the knots of its stance (feet in 3D, roller
    in height), on the knots exactly and on the 1 ms spline to a few mm."""
    frames = tuple(robot.foot_frames) + tuple(robot.roller_frames)
    step = int(round((plan.knot_t[1] - plan.knot_t[0]) / plan.dt))
    positions = np.empty((len(plan.t), len(frames), 3))
    for i, q in enumerate(plan.q):
        robot.forward(q)
        positions[i] = [robot.data.oMf[f].translation for f in frames]
    held = plan.knot_held
    for j in range(len(frames)):
        axes = slice(2, 3) if CONTACT_POINTS[j] == ROLLER else slice(0, 3)
        for k in range(len(plan.knot_t) - 1):
            if held[k, j] and held[k + 1, j]:
                seg = positions[k * step : (k + 1) * step + 1, j, axes]
                assert np.ptp(seg, axis=0).max() < 3e-3
                assert np.abs(seg[-1] - seg[0]).max() < 1e-6


def check_collisions(plan, every: int = 5, column: ColumnConfig | None = None) -> None:
    """No robot-tray or robot-robot penetration deeper than 1 mm in MuJoCo's scene (the default
    column, or ``column``)."""
    step = int(round((plan.knot_t[1] - plan.knot_t[0]) / plan.dt))
    k = np.minimum(np.arange(len(plan.t)) // step, len(plan.knot_t) - 1)
    k1 = np.minimum(k + 1, len(plan.knot_t) - 1)
    allowed = plan.knot_held[k] | plan.knot_held[k1] | plan.active
    column = ColumnConfig() if column is None else column
    report = mujoco_collisions(plan.q[::every], allowed[::every], column)
    assert report["worst_m"] == 0.0, report["pairs"]


def tray_gap(plan, every: int = 5, column: ColumnConfig | None = None, search_m: float = 0.02):
    """(gap m, "robot geom/tray geom", sample) of the closest approach of the robot's links (the
    feet and the roller, which touch the trays, aside) to a tray on every ``every``-th 1 ms
    sample, in MuJoCo's geometry; a gap of ``search_m`` means none nearer. The links get
    ``search_m`` of margin, so that MuJoCo's own collision pass finds every pair within it."""
    from manway.robot.conventions import q_pin_to_mj
    from manway.world import build_scene, robot_body_ids

    model = build_scene(ColumnConfig() if column is None else column)
    data = mujoco.MjData(model)
    on_robot = np.isin(model.geom_bodyid, list(robot_body_ids(model)))
    links = on_robot.copy()
    for name in CONTACT_POINTS:
        links[model.geom(name if name == ROLLER else f"{name}_foot").id] = False
    model.geom_margin[links] = search_m
    best = (search_m, "", -1)
    for i in range(0, len(plan.t), every):
        data.qpos[:] = q_pin_to_mj(plan.q[i])
        mujoco.mj_fwdPosition(model, data)
        for c in data.contact[: data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if on_robot[g1] != on_robot[g2] and (links[g1] or links[g2]) and c.dist < best[0]:
                best = (float(c.dist), f"{model.geom(g1).name}/{model.geom(g2).name}", i)
    return best


def check_tracked(metrics: dict, direction: str) -> None:
    """A transition run's metrics: it succeeded, on the plan, without a collision."""
    assert metrics["direction"] == direction
    assert metrics["success"], metrics
    assert metrics["plan_completed"] and not metrics["aborted"]
    assert metrics["final_feet_on_target_tray"] == ["FL", "FR", "RL", "RR"]
    assert metrics["unplanned_collisions"] == 0, metrics["unplanned_pairs_first_t_s"]
    assert metrics["min_clearance_to_manway_edges_m"] > 0.0
    # The feet pass the edges (their centres under the plates' top) without touching them.
    assert metrics["min_foot_clearance_to_manway_edges_m"] > 0.0
    assert metrics["final_base_position_error_m"] < 0.01
    assert metrics["final_base_orientation_error_rad"] < 0.03
    assert max(abs(a) for a in metrics["final_tilt_rad"]) < 0.05
    assert metrics["max_base_position_error_m"] < 0.10
    assert metrics["max_torque_ratio"] <= 1.0
    assert metrics["qp_failures"] == 0
    # The clock waits for touch-downs, but not for long: the plan is tracked, not replaced.
    assert metrics["waited_for_touchdown_s"] < 1.0
    # A caught touch-down's late contact lands soon, with the clock running.
    assert metrics["late_touchdown_s"] < 0.5
    assert metrics["duration_s"] == pytest.approx(8.0 + metrics["waited_for_touchdown_s"], abs=0.01)
