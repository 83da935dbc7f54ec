"""Transitions below the column's top: the tray above bounds the robot from above (``ceiling``
rows), the arm is low at both ends, and a plan stays on trays of its own kind."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from manway.errors import ConfigError, GeometryError
from manway.experiments import load_experiment
from manway.experiments.transition import column_for, plan_tray, run_transition
from manway.experiments.walk import TrayAboveClearance
from manway.geometry import Manway
from manway.robot.description import ARM_LOW_Q
from manway.sim.ground_truth import SceneTruth
from manway.sim.plant import MuJoCoPlant
from manway.transition import (
    TransitionConfig,
    TransitionGeometry,
    load_default_plan,
    save_plan,
    transition_poses,
)
from manway.transition.library import plan_for_spacing, transition_config
from manway.transition.placement import place_plan
from manway.transition.poses import PoseConfig
from manway.transition.problem import TransitionProblem
from manway.world import ColumnConfig, TrayConfig, manway_column

from .transition_checks import (
    check_collisions,
    check_contact_forces,
    check_dynamics,
    check_held_contacts,
    check_limits,
    check_rest_and_knots,
    check_tracked,
    tray_gap,
)

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
SPACING_M = ColumnConfig().spacing_m


@pytest.fixture(scope="module")
def below_top():
    return TransitionProblem("down", transition_config(SPACING_M, tray_above=True))


def test_geometry_of_a_tray_below_the_top():
    column = ColumnConfig(
        trays=(TrayConfig(manway=Manway(center=(0.2, 0.1))), TrayConfig(), TrayConfig(None))
    )
    top = TransitionGeometry.from_column(column, 0)
    middle = TransitionGeometry.from_column(column, 1)
    assert (top.tray_above, top.ceiling_z, top.tray_index()) == (False, None, 0)
    assert middle.tray_above and middle.tray_index() == 1
    assert middle.upper_z_m == pytest.approx(-SPACING_M)
    # The underside of the tray above, in the manway frame.
    assert middle.ceiling_z == pytest.approx(SPACING_M - column.thickness_m)
    assert TransitionGeometry.from_dict(middle.as_dict()) == middle
    # A height between trays, or a tray above the top one, is no tray of a column.
    with pytest.raises(GeometryError, match="no tray"):
        dataclasses.replace(middle, upper_z_m=-0.2).tray_index()
    with pytest.raises(GeometryError, match="no tray"):
        dataclasses.replace(top, tray_above=True).tray_index()
    with pytest.raises(GeometryError, match="true or false"):
        TransitionGeometry(tray_above=1)


def test_the_tray_must_be_one_with_a_manway_and_a_tray_below():
    with pytest.raises(GeometryError, match="tray must be in 0..0"):
        TransitionConfig(tray=1)
    solid = ColumnConfig(trays=(TrayConfig(None), TrayConfig(None), TrayConfig(None)))
    with pytest.raises(GeometryError, match="no manway"):
        TransitionConfig(column=solid, tray=1)
    with pytest.raises(ConfigError, match="tray must be an integer"):
        TransitionConfig(tray=0.0)


def test_ceiling_rows_only_below_the_top(below_top):
    kinds = [row.kind for row in below_top.clearance_info]
    body = below_top.body
    # Every sphere and both ends of every capsule.
    assert kinds.count("ceiling") == len(body.spheres) + 2 * len(body.capsules)
    ceiling = {i for i, row in enumerate(below_top.clearance_info) if row.kind == "ceiling"}
    assert ceiling <= set(below_top.midpoint_rows)
    top = TransitionConfig()
    assert TransitionGeometry.from_column(top.column, top.tray).ceiling_z is None


def test_a_ceiling_row_is_the_depth_under_the_tray_above(below_top, robot):
    """The roller's row at the start pose: the plate's underside minus the roller's top, minus
    the clearance, with the roller's position from Pinocchio's forward kinematics."""
    p = below_top
    q = p.q_start
    values = np.array(p.f_clear(q)).ravel()
    row = next(
        i for i, r in enumerate(p.clearance_info) if r.kind == "ceiling" and r.part == "roller"
    )
    robot.forward(q)
    roller_z = p.geometry.to_local(robot.data.oMf[robot.roller_frames[0]].translation)[2]
    expected = p.geometry.ceiling_z - roller_z - p.roller_radius - p.config.env_clearance_m
    assert values[row] == pytest.approx(expected, abs=1e-9)
    # The low arm fits under the tray above with room to spare at both ends.
    rows = [i for i, r in enumerate(p.clearance_info[: values.size]) if r.kind == "ceiling"]
    assert values[rows].min() > 0.02
    assert np.array(p.f_clear(p.q_end)).ravel()[rows].min() > 0.02


def test_the_stowed_arm_under_a_tray_above_is_refused_before_a_solve():
    config = dataclasses.replace(transition_config(SPACING_M, tray_above=True), poses=PoseConfig())
    with pytest.raises(ConfigError, match="start pose collides: ceiling .* tray_above"):
        TransitionProblem("down", config)


def test_the_low_arm_problem_starts_and_ends_with_the_arm_low(below_top, robot):
    arm = robot.model.joints[robot.model.getJointId("arm_yaw")].idx_q
    n = len(ARM_LOW_Q)
    np.testing.assert_allclose(below_top.q_start[arm : arm + n], ARM_LOW_Q)
    np.testing.assert_allclose(below_top.q_end[arm : arm + n], ARM_LOW_Q)


def test_a_plan_moves_down_the_column_only_if_made_below_the_top():
    plan = load_default_plan("down")
    assert plan_tray(plan) == 0
    with pytest.raises(GeometryError, match="no tray"):
        place_plan(plan, Manway(), upper_z_m=-SPACING_M)
    with pytest.raises(GeometryError, match="finite"):
        place_plan(plan, Manway(), upper_z_m=float("nan"))


def test_a_plan_moved_to_a_lower_tray_is_the_same_motion_lower(tmp_path):
    """A plan made below the top (faked: the shipped one's geometry relabelled, which is what
    the placement reads) moved two trays further down: the base lowered by two spacings, all
    else equal, and its column puts the manway in that tray."""
    plan = load_default_plan("down")
    metadata = dict(plan.metadata)
    metadata["geometry"] = {**plan.metadata["geometry"], "upper_z_m": -SPACING_M}
    metadata["geometry"]["tray_above"] = True
    labelled = dataclasses.replace(plan, metadata=metadata)
    moved = place_plan(labelled, Manway(center=(0.4, 0.2)), upper_z_m=-3 * SPACING_M)
    assert plan_tray(moved) == 3
    np.testing.assert_allclose(moved.q[:, 2], plan.q[:, 2] - 2 * SPACING_M, atol=1e-12)
    np.testing.assert_allclose(moved.q[:, :2], plan.q[:, :2] + [-0.1, 0.2], atol=1e-12)
    np.testing.assert_allclose(moved.q[:, 3:7], plan.q[:, 3:7], atol=1e-12)
    np.testing.assert_array_equal(moved.q[:, 7:], plan.q[:, 7:])
    assert moved.metadata["placed_from"]["upper_z_m"] == pytest.approx(-SPACING_M)
    column = column_for(moved)
    assert [t.manway is not None for t in column.trays] == [False, False, False, True, False]
    assert column.tray_top_z(3) == pytest.approx(-3 * SPACING_M)


def test_the_scene_truth_borders_the_manway_of_its_tray():
    manway = Manway()
    column = manway_column(manway, trays_above=1)
    plant = MuJoCoPlant(column=column)
    scene = SceneTruth(plant, column, tray=1)
    names = {plant.model.geom(g).name for g in scene.edge_geoms}
    assert names and all(name.startswith("tray1_plate") for name in names)
    assert SceneTruth(plant, column, tray=0).edge_geoms == []
    with pytest.raises(ConfigError, match="tray must be in 0..2"):
        SceneTruth(plant, column, tray=3)


def test_the_start_pose_clears_the_tray_above_in_mujoco(below_top):
    """MuJoCo's own geometry: at the start pose in the three-tray column only the feet touch
    anything (the tray they stand on, if their spheres reach into it), and the robot's highest
    point is more than the plan's clearance under the tray above (the proxies cover the links,
    so MuJoCo's links sit lower)."""
    plant = MuJoCoPlant(column=manway_column(Manway(), trays_above=1))
    plant.reset(q=below_top.q_start)
    m, d = plant.model, plant.data
    touching = {m.geom(g).name for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
    assert all(n.endswith("_foot") or n.startswith("tray1_") for n in touching)
    clearance = TrayAboveClearance(plant, 1)
    assert clearance.clearance_m(d) > below_top.config.env_clearance_m


# --- the plans below the top, shipped under their key (tracking in MuJoCo: slow) --------------


@pytest.mark.parametrize("direction", ["down", "up"])
def test_the_plans_below_the_top_at_the_default_spacing_are_shipped(
    direction, tmp_path, monkeypatch
):
    """A fresh install finds them in the package, not by a solve; a problem that changes
    without them being solved again fails here (their key is the problem's)."""
    import manway.transition.library as library

    def no_solve(*args, **kwargs):
        raise AssertionError("the shipped plan below the top was missed and solved")

    monkeypatch.setattr(library, "plan_transition", no_solve)
    plan = library.plan_for_spacing(direction, SPACING_M, cache_dir=tmp_path, tray_above=True)
    assert plan.metadata["geometry"]["tray_above"]
    assert not any(tmp_path.iterdir())
    key = library.plan_key(direction, transition_config(SPACING_M, tray_above=True))
    assert (library.shipped_plans_dir() / f"transition_{direction}_{key[:20]}.npz").is_file()


@pytest.fixture(scope="module", params=["down", "up"])
def plan_below_top(request):
    return plan_for_spacing(request.param, SPACING_M, tray_above=True)


def test_the_plans_below_the_top_are_physical_and_clear_all_three_trays(plan_below_top, robot):
    plan = plan_below_top
    config = transition_config(SPACING_M, tray_above=True)
    problem_q = transition_poses(
        plan.direction, robot, TransitionGeometry.from_column(config.column, 1), config.poses
    )
    assert plan.metadata["solver"]["success"]
    assert plan.metadata["solver"]["violation"]["max"] <= config.solver.accept_violation
    assert plan_tray(plan) == 1
    check_rest_and_knots(plan, *problem_q, robot.model)
    check_limits(plan, robot)
    check_dynamics(plan, robot)
    check_contact_forces(plan, config)
    check_held_contacts(plan, robot)
    column = column_for(plan)
    check_collisions(plan, every=10, column=column)
    # MuJoCo's links keep clear of every tray, the one above included, along the 1 ms spline.
    gap, pair, sample = tray_gap(plan, column=column)
    assert gap >= 0.25 * config.env_clearance_m, (pair, sample)


@pytest.mark.slow
def test_the_plans_below_the_top_are_tracked_in_mujoco(plan_below_top, tmp_path):
    plan = plan_below_top
    path = tmp_path / f"transition_{plan.direction}"
    save_plan(plan, path)
    config = load_experiment(
        EXPERIMENTS / f"transition_{plan.direction}.toml", [f"plan='{path}'", "output.video=false"]
    )
    metrics = run_transition(config).metrics
    check_tracked(metrics, plan.direction)
    # The base ends on the tray below the manway's (down) or on the manway's own (up).
    target = 2 if plan.direction == "down" else 1
    assert metrics["final_base_height_above_target_m"] == pytest.approx(
        plan.q[-1, 2] + target * SPACING_M, abs=0.01
    )


def test_the_cli_solves_a_plan_below_the_top_only_into_a_file_of_its_own(capsys):
    from manway.cli import main

    assert main(["transition", "plan", "--direction", "down", "--tray-above", "--quiet"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["transition", "plan", "--direction", "up", "--spacing-m", "0.5"]) == 2
