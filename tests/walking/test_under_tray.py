"""Walking on a lower tray, under the tray above: the arm in its low pose clears that tray.

The scene is the walk experiment's with ``tray = 1``: three solid trays 0.458 m apart, the robot
on the second, 0.438 m of room under the top tray's 2 cm plate. Each walk runs the experiment's
own loop on the default, estimated sensing, from standing with the arm already in its pose, and
is scored on MuJoCo's geometry (:class:`manway.experiments.walk.TrayAboveClearance`).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from manway.controller import ControllerConfig
from manway.errors import ConfigError
from manway.experiments.specs import OutputConfig
from manway.experiments.walk import (
    TrayAboveClearance,
    WalkConfig,
    open_column,
    simulate_walk,
    start_q,
    walk_metrics,
)
from manway.polygon import support_margin
from manway.robot import RobotModel
from manway.sim.plant import MuJoCoPlant

#: The least clearance a walk with the low arm must keep to the tray above, m: the standing
#: robot has 59 mm; the trunk bobs and pitches by a few mm while walking.
MARGIN_M = 0.04
#: Mean velocity tolerance, relative to the command.
VELOCITY_RTOL = 0.2
#: Least distance (m) of the true CoM inside the three stance feet while a leg swings, as for
#: the stowed arm (tests/walking/test_walk.py). With the low arm the crawl measures 2.1 cm when
#: it plans with the low arm's CoM, 1.0 cm when it plans with the stowed arm's.
CRAWL_MARGIN_M = 0.015


def _config(gait: str, arm_pose: str, duration_s: float, vx_mps: float) -> WalkConfig:
    return WalkConfig(
        gait=gait,
        vx_mps=vx_mps,
        duration_s=duration_s,
        tray=1,
        controller=ControllerConfig(arm_pose=arm_pose),
        output=OutputConfig(video=False),
    )


def _plant(robot: RobotModel, arm_pose: str) -> MuJoCoPlant:
    plant = MuJoCoPlant(column=open_column(1.0, trays=3))
    plant.reset(q=start_q(robot, plant.column, 1, arm_pose))
    return plant


def _walk(config: WalkConfig, h_gait=None) -> dict:
    log, loop = simulate_walk(config, h_gait=h_gait)
    metrics = walk_metrics(log, loop)
    metrics["arrays"] = log.arrays()
    metrics["gaits"] = metrics["arrays"]["gait"]
    metrics["t_end"] = float(metrics["arrays"]["t"][-1])
    return metrics


def _assert_clears_the_tray_above(metrics: dict, config: WalkConfig, record_property) -> None:
    record_property(
        "min_clearance_to_tray_above_m", round(metrics["min_clearance_to_tray_above_m"], 4)
    )
    record_property("mean_velocity_body", [round(x, 4) for x in metrics["mean_velocity_body"]])
    assert not metrics["fell"], metrics["fall_reason"]
    assert metrics["t_end"] == pytest.approx(config.duration_s - 1e-3, abs=1e-6)
    assert metrics["tray_above_contact_ticks"] == 0
    assert metrics["min_clearance_to_tray_above_m"] > MARGIN_M


# --- geometry ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


def test_the_low_pose_is_below_the_room_under_a_tray_and_the_stowed_one_is_not(robot) -> None:
    """Forward kinematics of the standing robot on tray 1: the highest point of every collision
    geom against the top tray's underside; with the low arm, the same clearance from MuJoCo's own
    distance between each robot geom and each plate of that tray (an independent computation;
    for the stowed arm, which pierces the 2 cm plate, MuJoCo gives a penetration depth instead)."""
    room_m = open_column(1.0, trays=3).spacing_m - open_column(1.0, trays=3).thickness_m
    tops = {}
    for arm_pose in ("low", "stowed"):
        plant = _plant(robot, arm_pose)
        clearance = TrayAboveClearance(plant, 1)
        m, d = plant.model, plant.data
        trunk_z = d.qpos[2]
        tops[arm_pose] = float(np.max(clearance.highest_points_z(d)) - trunk_z)
        if arm_pose == "stowed":
            continue
        plates = sorted(clearance.tray_geom_ids)
        fromto = np.zeros(6)
        # Below a plate's underside, the distance is the height gap where the geom is under it.
        nearest = min(
            mujoco.mj_geomDistance(m, d, int(g), p, 1.0, fromto)
            for g in clearance.geom_ids
            for p in plates
        )
        assert nearest == pytest.approx(clearance.clearance_m(d), abs=1e-4)
    standing_m = start_q(robot, open_column(), 0, "low")[2]
    # The low arm's highest point is its base housing, 0.110 m above the trunk origin.
    assert tops["low"] == pytest.approx(0.110, abs=2e-3)
    assert standing_m + tops["low"] < room_m - MARGIN_M
    assert standing_m + tops["stowed"] > room_m


def test_the_walk_experiment_refuses_a_tray_it_does_not_build() -> None:
    with pytest.raises(ConfigError, match="walk.tray"):
        WalkConfig(tray=2)
    with pytest.raises(ConfigError, match="arm_pose"):
        ControllerConfig(arm_pose="high")


def test_the_stowed_arm_under_a_tray_hits_it(record_property) -> None:
    """The check can fail: stowed, the arm starts inside the top tray's plate; the fall monitor
    stops the walk on that contact."""
    config = _config("trot", "stowed", 0.2, 0.3)
    metrics = _walk(config)
    record_property("min_clearance_to_tray_above_m", metrics["min_clearance_to_tray_above_m"])
    assert metrics["min_clearance_to_tray_above_m"] < -0.03
    assert metrics["tray_above_contact_ticks"] > 0
    assert metrics["fell"] and "world" in metrics["fall_reason"]


# --- walks with the low arm ----------------------------------------------------------------------


def test_trot_with_the_low_arm_clears_the_tray_above(record_property) -> None:
    config = _config("trot", "low", 3.0, 0.3)
    metrics = _walk(config)
    _assert_clears_the_tray_above(metrics, config, record_property)
    assert metrics["mean_velocity_body"][0] == pytest.approx(0.3, rel=VELOCITY_RTOL)


@pytest.mark.slow
def test_crawl_with_the_low_arm_clears_the_tray_above(robot, record_property) -> None:
    """And keeps the true CoM (Pinocchio, measured q), which the low arm moves 18 mm forward,
    inside the triangle of the other three measured feet while a leg is up."""
    config = _config("crawl", "low", 4.0, 0.1)
    metrics = _walk(config)
    _assert_clears_the_tray_above(metrics, config, record_property)
    assert metrics["mean_velocity_body"][0] == pytest.approx(0.1, rel=VELOCITY_RTOL)
    a = metrics["arrays"]
    swinging = ~a["planned_contact"] & ~a["actual_contact"]
    ticks = np.flatnonzero(swinging.any(axis=1))
    assert len(ticks) > 0.2 * len(a["t"])
    margins = [
        support_margin(
            pin.centerOfMass(robot.model, robot.data, a["q"][k])[:2],
            np.delete(a["foot_position"][k, :, :2], int(np.flatnonzero(swinging[k])[0]), axis=0),
        )
        for k in ticks
    ]
    record_property("crawl_com_margin_min_m", round(float(min(margins)), 4))
    assert min(margins) >= CRAWL_MARGIN_M


#: The switch: the crawl is asked for between these base x (m), the trot elsewhere.
CRAWL_X_M = (0.1, 0.25)


def _crawl_window(base_xy_world: np.ndarray) -> float:
    return -1.0 if CRAWL_X_M[0] <= base_xy_world[0] < CRAWL_X_M[1] else 1.0


@pytest.mark.slow
def test_trot_crawl_trot_with_the_low_arm_clears_the_tray_above(record_property) -> None:
    config = _config("trot", "low", 5.0, 0.1)
    metrics = _walk(config, h_gait=_crawl_window)
    _assert_clears_the_tray_above(metrics, config, record_property)
    gaits = metrics["gaits"]
    changes = [str(g) for i, g in enumerate(gaits) if i == 0 or g != gaits[i - 1]]
    assert changes == ["trot", "crawl", "trot"]
