"""Campaigns: deterministic draws, validation before anything runs, a tiny campaign on local
Ray end to end with resume and replay, and the plan library."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from manway.cli import main
from manway.errors import ConfigError
from manway.experiments.approach import enforced_barrier
from manway.experiments.campaign import draw_scenario, load_campaign, replay, run_campaign
from manway.experiments.campaign_report import h_path_key, wilson_interval
from manway.experiments.campaign_run import run_perturbed
from manway.geometry import TRAY_SPACING_M
from manway.sim.sensors import SensorConfig
from manway.viewer import open_replay

CAMPAIGN = Path(__file__).resolve().parents[2] / "experiments" / "campaign.toml"
MAIN_JOB = CAMPAIGN.with_name("campaign_descent.toml")
COLUMN = CAMPAIGN.with_name("campaign_column.toml")
#: A run this short cannot reach the goal: the campaign's machinery is what is tested.
SHORT = 'campaign.overrides=["mission.timeout_s=2.0"]'


def test_the_same_seed_draws_the_same_scenarios():
    a, b = load_campaign(CAMPAIGN), load_campaign(CAMPAIGN)
    for k in range(4):
        x, y = draw_scenario(a, k), draw_scenario(b, k)
        assert x.overrides == y.overrides
        assert x.perturbation == y.perturbation
        assert x.factors == y.factors
        assert x.config == y.config
    assert draw_scenario(a, 0).factors != draw_scenario(a, 1).factors
    other = load_campaign(CAMPAIGN, ["campaign.seed=1"])
    assert draw_scenario(other, 0).factors != draw_scenario(a, 0).factors


def test_draws_stay_in_their_ranges_and_reach_the_experiment_config():
    campaign = load_campaign(CAMPAIGN)
    physics = campaign.config.physics
    for k in range(8):
        s = draw_scenario(campaign, k)
        f = s.factors
        assert physics.foot_friction[0] <= f["foot_friction"] <= physics.foot_friction[1]
        assert physics.payload_kg[0] <= f["payload_kg"] <= physics.payload_kg[1]
        assert s.config.manway.center_m == (f["manway_center_x_m"], f["manway_center_y_m"])
        assert s.config.start.yaw_rad == f["start_yaw_rad"]
        assert s.config.output.video is False
        assert s.perturbation.physics.foot_friction == f["foot_friction"]
        assert len(s.perturbation.pushes) <= 2
        assert all(math.hypot(*p.dv_mps) <= 0.3 for p in s.perturbation.pushes)
        assert s.perturbation.spacing_m == TRAY_SPACING_M
        # The robot's sensing: its noise scaled, its latency and seeds drawn.
        sensors, default = s.config.sensing.sensors, SensorConfig()
        scale = f["sensing_noise_scale"]
        assert 0.5 <= scale <= 2.0
        assert sensors.dq_noise_radps == pytest.approx(default.dq_noise_radps * scale)
        assert sensors.foot_force_offset_n == default.foot_force_offset_n
        assert sensors.delay_ticks == f["sensing_latency_ticks"] and 0 <= sensors.delay_ticks <= 5
        assert s.config.sensing.fix.seed == sensors.seed == int(f["sensing_seed"])


def test_an_invalid_draw_is_drawn_again_and_counted():
    """Starts up to 0.1 m ahead are inside the filter's ellipse (h_path grown by its margins)
    in some draws: those are redrawn, the same way every time, and every final scenario starts
    outside it."""
    campaign = load_campaign(CAMPAIGN, ["geometry.start_x_m=[-0.1, 0.1]"])
    scenarios = [draw_scenario(campaign, k) for k in range(6)]
    assert sum(s.redraws for s in scenarios) > 0
    assert [s.redraws for s in scenarios] == [draw_scenario(campaign, k).redraws for k in range(6)]
    for s in scenarios:
        assert enforced_barrier(s.config).h(np.asarray(s.config.start.position_m)) >= 0.0


def test_a_campaign_whose_draws_all_fail_is_refused():
    campaign = load_campaign(
        CAMPAIGN, ["geometry.start_x_m=[0.4, 0.4]", "geometry.start_y_m=[0.0, 0.0]"]
    )
    with pytest.raises(ConfigError, match="draws failed validation"):
        draw_scenario(campaign, 0)


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("geometry.manway_yaw_rad=[0.2, 0.1]", "geometry.manway_yaw_rad"),
        ("physics.foot_friction=[nan, 1.0]", "physics.foot_friction"),
        ("physics.foot_grip=[0.4, 1.2]", "physics.foot_grip"),
        ("disturbance.push_count=[0.5, 2]", "disturbance.push_count"),
        ("sensing.noise=[0.0, 0.1]", "sensing.noise"),
        ('campaign.kind="walk"', "campaign.kind"),
        ("campaign.runs=0", "campaign.runs"),
        ('campaign.overrides=["mission.timeout=2.0"]', "mission.timeout"),
    ],
)
def test_a_malformed_campaign_is_a_config_error_before_anything_runs(tmp_path, override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_campaign(CAMPAIGN, [override])
    out = tmp_path / "c"
    assert main(["campaign", str(CAMPAIGN), "--out", str(out), "--set", override]) == 2
    assert not out.exists()


def test_the_main_job_draws_its_approach_and_whole_inch_spacings():
    """The geometry and sensing draws reach the main job's [approach]; its spacings are the
    shipped one +- whole inches."""
    campaign = load_campaign(MAIN_JOB)
    inch = 0.0254
    spacings = set()
    for k in range(12):
        s = draw_scenario(campaign, k)
        f, approach = s.factors, s.config.approach
        assert s.config.experiment == "descent"
        assert approach.manway.center_m == (f["manway_center_x_m"], f["manway_center_y_m"])
        assert approach.start.position_m == (f["start_x_m"], f["start_y_m"])
        assert approach.output.video is False
        assert approach.sensing.sensors.delay_ticks == f["sensing_latency_ticks"]
        offset = (s.perturbation.spacing_m - TRAY_SPACING_M) / inch
        assert abs(offset - round(offset)) < 1e-9 and abs(offset) <= 2 + 1e-9
        spacings.add(round(offset))
    assert len(spacings) >= 3


def test_the_column_mission_draws_its_top_manway_its_start_and_its_walks_sensing():
    """The column kind: the geometry draws move the top tray's manway and the start, the
    sensing draws reach every walk's template, the spacing is set in the file as the plant's;
    the lower trays stay where the file puts them, and every scenario's plans fit (a landing
    in a manway below is a redraw)."""
    from manway.experiments import load_experiment

    campaign = load_campaign(COLUMN)
    file = load_experiment(COLUMN.with_name("column.toml"))
    for k in range(4):
        s = draw_scenario(campaign, k)
        f, config = s.factors, s.config
        assert config.experiment == "column"
        top = config.trays[0].manway
        assert top.center_m == (f["manway_center_x_m"], f["manway_center_y_m"])
        assert top.yaw_rad == f["manway_yaw_rad"]
        assert config.start.position_m == (f["start_x_m"], f["start_y_m"])
        assert config.trays[1:] == file.trays[1:]
        assert config.spacing_m == s.perturbation.spacing_m == TRAY_SPACING_M
        assert config.walk.output.video is False
        sensors = config.walk.sensing.sensors
        assert sensors.delay_ticks == f["sensing_latency_ticks"]
        assert config.walk.sensing.fix.seed == sensors.seed == int(f["sensing_seed"])


def test_the_column_mission_runs_on_the_scenarios_plant(tmp_path, monkeypatch):
    """The column kind's runner hands the mission the file's column with the drawn physics and
    pushes, and refuses a scenario whose spacing is not the file's."""
    import dataclasses

    from manway.experiments import campaign_run
    from manway.experiments.result import RunResult

    s = draw_scenario(load_campaign(COLUMN, ["disturbance.push_count=[2, 2]"]), 0)
    seen = {}

    def mission(config, out_dir, progress, plant):
        seen["plant"] = plant
        return RunResult("column", True, {"success": True}, details={"walks": []})

    monkeypatch.setattr(campaign_run, "run_column", mission)
    result = run_perturbed(s.config, s.perturbation, tmp_path / "run")
    plant = seen["plant"]
    assert plant.column == s.config.column()
    assert plant.pushes == s.perturbation.pushes and len(plant.pushes) == 2
    for foot in ("FR", "FL", "RR", "RL"):
        friction = plant.model.geom_friction[plant.model.geom(f"{foot}_foot").id, 0]
        assert friction == pytest.approx(s.factors["foot_friction"])
    assert result.metrics["pushes_applied"] == 0
    assert math.isnan(result.metrics["min_foothold_clearance_m"])
    other = dataclasses.replace(s.perturbation, spacing_m=TRAY_SPACING_M + 0.0254)
    with pytest.raises(ConfigError, match="set spacing_m"):
        run_perturbed(s.config, other, tmp_path / "other")


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["geometry.tray_spacing_step_m=-0.01"], "tray_spacing_step_m"),
        (
            ["geometry.tray_spacing_offset_m=[0.01, 0.02]", "geometry.tray_spacing_step_m=0.0254"],
            "holds no multiple",
        ),
    ],
)
def test_a_spacing_step_that_fits_no_spacing_is_refused(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_campaign(MAIN_JOB, overrides)


@pytest.mark.parametrize("extra", [["--workers", "0"], ["--workers", "1", "--address", "x:1"]])
def test_workers_that_cannot_be_are_refused_before_anything_runs(tmp_path, extra):
    out = tmp_path / "c"
    assert main(["campaign", str(CAMPAIGN), "--out", str(out), *extra]) == 2
    assert not out.exists()


def test_wilson_interval():
    low, high = wilson_interval(8, 10)
    assert (round(low, 4), round(high, 4)) == (0.4902, 0.9433)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(5, 5)[1] == 1.0
    assert wilson_interval(0, 3)[0] == 0.0


@pytest.mark.slow
def test_a_tiny_campaign_runs_resumes_and_replays(tmp_path):
    out = tmp_path / "campaign"
    campaign = load_campaign(CAMPAIGN, ["campaign.runs=3", SHORT])
    summary = run_campaign(campaign, out, progress=False)
    assert summary["runs"] == 3 and summary["computed_runs"] == 3
    assert summary["engine"] == "ray" and summary["workers"] >= 1
    assert summary["succeeded"] + len(summary["failures"]) == 3
    assert summary["crashed"] == sum(f["stage"] == "crashed" for f in summary["failures"])
    low, high = summary["success_ci95"]
    assert low <= summary["success_rate"] <= high
    assert {f["stage"] for f in summary["failures"]} <= {"approach"}
    assert (out / "report.png").stat().st_size > 0
    table = pq.read_table(out / "runs.parquet").to_pylist()
    assert [row["run"] for row in table] == [0, 1, 2]
    for row in table:
        record = json.loads((out / "runs" / str(row["run"]) / "metrics.json").read_text())
        assert record["status"] == "done"
        assert record["config"]["mission"]["timeout_s"] == 2.0
        assert (
            row["factor_foot_friction"]
            == draw_scenario(campaign, row["run"]).factors["foot_friction"]
        )
        key = h_path_key(row)
        assert key is not None and row[key] == record[key]
        # `manway view DIR --run K` opens the scenario's replay: its frames span the run.
        recorded = open_replay(out, row["run"])
        assert recorded.t_s[-1] == pytest.approx(record["sim_duration_s"], abs=0.05)

    # Resume: only the run whose record is missing or not done is computed again.
    kept = out / "runs" / "0" / "metrics.json"
    before = kept.stat().st_mtime_ns
    (out / "runs" / "2" / "metrics.json").unlink()
    again = run_campaign(campaign, out, progress=False)
    assert again["computed_runs"] == 1
    assert kept.stat().st_mtime_ns == before
    assert json.loads((out / "runs" / "2" / "metrics.json").read_text())["status"] == "done"
    nothing = run_campaign(campaign, out, progress=False)
    assert nothing["computed_runs"] == 0

    # Another campaign in the same directory is refused.
    with pytest.raises(ConfigError, match="another campaign"):
        run_campaign(load_campaign(CAMPAIGN, ["campaign.seed=7", SHORT]), out, progress=False)

    # Replay: the same metrics, bit for bit, timings excepted; the video written.
    result, differ = replay(out, 1)
    assert differ == {}
    assert result.video is not None and result.video.exists()
    assert result.video.parent == out / "runs" / "1" / "replay"


@pytest.mark.slow
def test_a_main_job_campaign_judges_its_runs_on_their_whole_run(tmp_path):
    """Kind descent end to end on Ray: a run stopped in its approach (too short a timeout)
    is a failure of stage approach, its row carries the run-wide safety figures, and its
    replay opens. The shipped spacing: the machinery, not the plan library, is tested."""
    out = tmp_path / "main_job"
    overrides = [
        "campaign.runs=1",
        "geometry.tray_spacing_offset_m=[0.0, 0.0]",
        'campaign.overrides=["approach.mission.timeout_s=2.0"]',
    ]
    summary = run_campaign(load_campaign(MAIN_JOB, overrides), out, progress=False)
    assert summary["runs"] == 1 and summary["succeeded"] == 0
    assert summary["failures"][0]["stage"] == "approach"
    (row,) = pq.read_table(out / "runs.parquet").to_pylist()
    record = json.loads((out / "runs" / "0" / "metrics.json").read_text())
    assert record["experiment"] == "descent" and record["failed_stage"] == "approach"
    for key in ("touchdowns_in_manway", "feet_into_manway", "min_h_path_paper", "fell"):
        assert row[key] == record[key] == record["approach"][key]
    # The replay spans the approach and the safe stop the mission ended in.
    span = record["approach"]["sim_duration_s"] + record["safe_stop"]["duration_s"]
    assert open_replay(out, 0).t_s[-1] == pytest.approx(span, abs=0.05)


@pytest.mark.slow
def test_the_main_job_that_fell_and_then_left_its_ascent_plan_in_a_campaign_now_succeeds(tmp_path):
    """Scenario 2 of the main job's campaign, seed 3: a tray of friction 0.57, 2.2 kg of payload
    ahead and left of the trunk, motors at 95 %, 5 ms of sensing latency. With the QP's friction
    cone at 0.6 the FR foot slid in the trot's turn in place and the robot fell at 26.5 s; with
    the cone at LEAST_FOOT_FRICTION (0.4) it walked on, and its ascent, planned with 5 N on the
    rear feet, lifted one off the upper tray and left the plan 10 cm. At 15 N it succeeds."""
    scenario = draw_scenario(load_campaign(MAIN_JOB, ["campaign.seed=3"]), 2)
    assert scenario.factors["foot_friction"] == pytest.approx(0.571, abs=1e-3)
    result = run_perturbed(scenario.config, scenario.perturbation, tmp_path)
    m = result.metrics
    assert result.success, result.failure_reason
    assert not m["fell"] and m["feet_into_manway"] == 0 and m["touchdowns_in_manway"] == 0
    assert m["min_h_path_paper"] >= 0.0
    for name in ("descent", "ascent"):
        stage = m[name]
        assert stage["success"] and stage["unplanned_collisions"] == 0, name
    # Planned at 5 N on the rear feet, the ascent strayed 10 cm; now 1.9 cm.
    assert m["ascent"]["max_base_position_error_m"] < 0.05


@pytest.mark.slow
def test_a_plan_for_another_spacing_is_solved_once_and_cached(tmp_path, monkeypatch):
    import manway.transition.library as library

    spacing = TRAY_SPACING_M + 0.0508
    plan = library.plan_for_spacing("down", spacing, cache_dir=tmp_path)
    assert plan.metadata["geometry"]["d_L_m"] == pytest.approx(spacing)
    assert plan.q[-1, 2] < plan.q[0, 2] - 0.9 * spacing + 0.1
    assert len(list(tmp_path.glob("*.json"))) == 1
    assert not list(tmp_path.glob(".*"))

    def no_solve(*args, **kwargs):
        raise AssertionError("a cached plan was solved again")

    monkeypatch.setattr(library, "plan_transition", no_solve)
    cached = library.plan_for_spacing("down", spacing, cache_dir=tmp_path)
    assert (cached.q == plan.q).all()


def test_the_shipped_spacing_is_the_shipped_plan(tmp_path, monkeypatch):
    import manway.transition.library as library
    from manway.transition import load_default_plan
    from manway.transition.config import TransitionConfig
    from manway.transition.library import plan_for_spacing, plan_key
    from manway.world import ColumnConfig

    shipped = plan_for_spacing("up", TRAY_SPACING_M, cache_dir=tmp_path)
    assert (shipped.q == load_default_plan("up").q).all()
    assert not any(tmp_path.iterdir())
    a = plan_key("down", TransitionConfig(column=ColumnConfig(spacing_m=0.5)))
    b = plan_key("down", TransitionConfig(column=ColumnConfig(spacing_m=0.51)))
    c = plan_key("up", TransitionConfig(column=ColumnConfig(spacing_m=0.5)))
    # The same model at another path is the same plan.
    from manway.robot.description import MJCF_PATH

    moved = tmp_path / "robot.xml"
    moved.write_bytes(MJCF_PATH.read_bytes())
    elsewhere = TransitionConfig(column=ColumnConfig(spacing_m=0.5), mjcf_path=moved)
    assert plan_key("down", elsewhere) == a
    # Another formulation of the same problem (its rows changed) is another plan.
    monkeypatch.setattr(library, "FORMULATION", library.FORMULATION + 1)
    d = plan_key("down", TransitionConfig(column=ColumnConfig(spacing_m=0.5)))
    assert len({a, b, c, d}) == 4
