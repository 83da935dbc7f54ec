"""The scorers' view of the feet at the manway's edges (SceneTruth), against the geometry
worked out by hand: the hole's rectangle, the plates' 2 cm thickness and the foot spheres."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from manway.robot import RobotModel
from manway.robot.facts import FOOT_RADIUS_M
from manway.sim.ground_truth import SceneTruth
from manway.sim.plant import MuJoCoPlant

#: The plates' thickness in the default column, m: their top at 0, their underside at -2 cm.
PLATE_M = 0.02


def _turned_in_the_hole(robot: RobotModel, x_m: float, foot_z_m: float) -> np.ndarray:
    """The standing pose turned by 90 degrees (its 0.26 m wide stance along x fits the hole's
    0.381 m, its 0.37 m long one along y the hole's 0.56 m), moved so that the feet's centres
    are at height ``foot_z_m`` and the base at ``x_m``."""
    q = robot.standing_q.copy()
    robot.forward(q)
    feet_z = np.mean([robot.data.oMf[f].translation[2] for f in robot.foot_frames])
    placement = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, np.pi / 2), np.zeros(3))
    q[:7] = pin.SE3ToXYZQUAT(placement * pin.XYZQUATToSE3(q[:7]))
    q[0], q[2] = x_m, q[2] - feet_z + foot_z_m
    return q


def _scene(q: np.ndarray) -> tuple[MuJoCoPlant, SceneTruth, np.ndarray]:
    plant = MuJoCoPlant()
    plant.reset(q=q)
    robot = RobotModel()
    return plant, SceneTruth(plant, plant.column, 0), robot.foot_positions(q)


def _inside_gap_m(feet: np.ndarray, plant: MuJoCoPlant) -> float:
    """The feet's least distance to the hole's sides, sphere radius taken off (feet inside it,
    between the plates' top and underside)."""
    manway = plant.column.trays[0].manway
    assert manway is not None and manway.yaw == 0.0
    x0 = manway.center[0] - manway.size_x / 2
    x1 = manway.center[0] + manway.size_x / 2
    y0, y1 = manway.center[1] - manway.size_y / 2, manway.center[1] + manway.size_y / 2
    x, y = feet[:, 0], feet[:, 1]
    return float(np.min([x - x0, x1 - x, y - y0, y1 - y]) - FOOT_RADIUS_M)


@pytest.mark.parametrize("x_m", [0.5, 0.47, 0.53])
def test_feet_in_the_hole_are_as_far_from_its_edges_as_the_geometry_says(x_m: float) -> None:
    plant, scene, feet = _scene(_turned_in_the_hole(RobotModel(), x_m, -PLATE_M / 2))
    expected = _inside_gap_m(feet, plant)
    assert 0.0 < expected < 0.05
    assert scene.feet_below_edges_clearance() == pytest.approx(expected, abs=1e-6)
    assert scene.feet_against_edges() == []


def test_a_foot_struck_against_an_edge_is_named_and_one_standing_on_a_plate_is_not() -> None:
    robot = RobotModel()
    # Shifted along x until the feet on the +x side are 3 mm into the hole's far face.
    centred = _turned_in_the_hole(robot, 0.5, -PLATE_M / 2)
    plant, _, feet = _scene(centred)
    shift = _inside_gap_m(feet, plant) + 0.003
    plant, scene, _ = _scene(_turned_in_the_hole(robot, 0.5 + shift, -PLATE_M / 2))
    assert scene.feet_below_edges_clearance() == pytest.approx(-0.003, abs=1e-6)
    struck = scene.feet_against_edges()
    assert struck and all(plate.startswith("tray0_plate") for _, plate in struck)
    assert {foot for foot, _ in struck} <= {"FR_foot", "FL_foot", "RR_foot", "RL_foot"}
    # Standing on the top tray: the feet touch the plates from above, none passes an edge.
    plant = MuJoCoPlant()
    plant.reset()
    scene = SceneTruth(plant, plant.column, 0)
    assert scene.feet_against_edges() == []
    assert scene.feet_below_edges_clearance(cap_m=0.3) == 0.3
