"""The down plan tracked with an unmodelled payload on the trunk's front: the tracker identifies
it while it settles and its QP carries it, so the trunk stays near the plan (without the
identification the payload held it 0.03 rad nose-down to the end)."""

from pathlib import Path

import pytest

from manway.experiments import load_experiment
from manway.experiments.transition import column_for, plan_tray, track
from manway.sim.ground_truth import SceneTruth
from manway.sim.physics import DisturbedPlant, PhysicsConfig, apply_physics
from manway.transition import load_default_plan
from manway.transition.placement import place_plan
from manway.world import build_scene

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
PAYLOAD_KG = 2.9
PAYLOAD_AT_M = (0.1, -0.03, 0.05)


def _down(window_s: float) -> dict:
    overrides = [
        "output.video=false",
        "tracking.settle_s=1.0",
        f"tracking.load_window_s={window_s}",
    ]
    config = load_experiment(EXPERIMENTS / "transition_down.toml", overrides)
    plan = place_plan(load_default_plan("down"), config.manway.manway())
    column = column_for(plan)
    model = build_scene(column)
    apply_physics(model, PhysicsConfig(payload_kg=PAYLOAD_KG, payload_position_m=PAYLOAD_AT_M))
    plant = DisturbedPlant(model, column)
    plant.reset(q=plan.q[0])
    return track(plant, SceneTruth(plant, column, plan_tray(plan)), plan, config).metrics


@pytest.mark.slow
def test_an_identified_payload_keeps_the_trunk_on_the_plan():
    loaded, blind = _down(0.5), _down(0.0)
    assert loaded["success"] and blind["success"]
    load = loaded["trunk_load"]
    assert load["identified"] and load["applied"]
    assert load["mass_kg"] == pytest.approx(PAYLOAD_KG, abs=0.3)
    assert load["first_moment_kgm"][0] == pytest.approx(PAYLOAD_KG * PAYLOAD_AT_M[0], abs=0.05)
    assert not blind["trunk_load"]["identified"] and blind["trunk_load"]["mass_kg"] == 0.0
    assert (
        loaded["final_base_orientation_error_rad"] < 0.5 * blind["final_base_orientation_error_rad"]
    )
    assert loaded["max_base_position_error_m"] < blind["max_base_position_error_m"]
