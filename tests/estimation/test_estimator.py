"""The estimator and the contact detector on a recorded closed-loop trot, against MuJoCo's
ground truth (used here only, to score)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from manway.errors import ConfigError
from manway.estimation import (
    ContactConfig,
    ContactDetector,
    EstimatorConfig,
    ManwayFix,
    ManwayFixConfig,
    StateEstimator,
    fuse_manway_fix,
)
from manway.geometry import Manway
from manway.robot.conventions import base_rotation, yaw_of
from tests.estimation.recording import Recording, record_trot, replay

DURATION_S = 10.0
#: Seconds between the samples the NEES averages: about the errors' correlation time.
NEES_SPACING_S = 0.25
#: A contact counts as true when MuJoCo lists it and it carries more than this, N (at lift-off
#: an unloaded ball stays in the list for some 10 ms while the leg starts to rise).
LOADED_N = 1.0


@pytest.fixture(scope="module")
def trot() -> Recording:
    recording = record_trot(DURATION_S)
    assert not recording.fell
    return recording


@pytest.fixture(scope="module")
def replayed(trot, robot):
    return replay(trot, StateEstimator(robot), ContactDetector(robot))


def _velocity_errors(trot, estimates) -> np.ndarray:
    truth = np.array([base_rotation(s.q) @ s.v[:3] for s in trot.truth])
    est = np.array([base_rotation(e.state.q) @ e.state.v[:3] for e in estimates])
    return est - truth


def test_velocity_rms_error_is_within_5_cm_per_s(trot, replayed):
    err = _velocity_errors(trot, replayed[0])
    assert math.sqrt(np.mean(np.sum(err**2, axis=1))) <= 0.05


def test_heading_drifts_less_than_a_degree_in_10_s(trot, replayed):
    err = [
        math.remainder(yaw_of(e.state.q) - yaw_of(s.q), 2 * math.pi)
        for e, s in zip(replayed[0], trot.truth, strict=True)
    ]
    assert max(abs(e) for e in err) <= math.radians(1.0)


def test_velocity_nees_is_within_its_chi_square_bounds(trot, replayed):
    """The time-averaged NEES of the velocity, e^T P^-1 e, over samples NEES_SPACING_S apart
    after the first second, lies in the 95 % interval of chi2(3 n) / n."""
    estimates = replayed[0]
    err = _velocity_errors(trot, estimates)
    ticks = range(1000, len(estimates), int(NEES_SPACING_S * 1000))
    nees = [err[k] @ np.linalg.solve(estimates[k].velocity_covariance_m2ps2, err[k]) for k in ticks]
    n = len(nees)
    low, high = chi2.ppf([0.025, 0.975], 3 * n) / n
    assert low <= np.mean(nees) <= high


def test_position_covariance_covers_the_drift(trot, replayed):
    """Without a fix the position drifts; the filter's 3 sigma covers it (the safety margin
    relies on it)."""
    final = replayed[0][-1]
    err = final.state.q[:3] - trot.truth[-1].q[:3]
    assert np.all(np.abs(err) <= 3.0 * np.sqrt(np.diag(final.position_covariance_m2)))


def _f1(truth: np.ndarray, detected: np.ndarray) -> float:
    tp = np.sum(truth & detected)
    return 2 * tp / (2 * tp + np.sum(truth != detected))


def test_contact_detection_f1_and_touchdown_delay(trot, replayed):
    detected = replayed[1][:, :4]
    loaded = trot.contact[:, :4] & (trot.normal_force_n[:, :4] > LOADED_N)
    assert _f1(loaded, detected) >= 0.97
    delays = []
    for i in range(4):
        truth = trot.contact[:, i]
        for k in np.flatnonzero(truth[1:] & ~truth[:-1]) + 1:
            if truth[k : k + 20].all():  # a touchdown, not a flicker
                found = np.flatnonzero(detected[k : k + 100, i])
                delays.append(found[0] if found.size else 100)
    assert len(delays) >= 4 * 10
    assert np.percentile(delays, 95) <= 15  # ticks of 1 ms


def test_roller_is_not_detected_while_the_arm_is_free(replayed):
    assert not replayed[1][:, 4].any()


def test_without_the_schedule_detection_still_works(trot, robot):
    _, detected, _ = replay(trot, StateEstimator(robot), ContactDetector(robot), use_plan=False)
    loaded = trot.contact[:, :4] & (trot.normal_force_n[:, :4] > LOADED_N)
    assert _f1(loaded, detected[:, :4]) >= 0.95


def test_torque_based_reaction_carries_the_weight(trot, robot):
    """In double support the four feet's torque-based vertical reactions sum to about m g."""
    detector = ContactDetector(robot)
    sums = []
    for k in range(2000, len(trot.low), 97):
        if trot.contact[k, :4].sum() == 2:
            forces = detector.reaction_forces(trot.low[k], base_rotation(trot.truth[k].q))
            sums.append(forces[:4][trot.contact[k, :4]].sum())
    assert np.median(sums) == pytest.approx(robot.total_mass * 9.81, rel=0.15)


def test_manway_fix_bounds_the_position_error(trot, robot):
    """A manway 4 m ahead of the start, seen at 10 Hz: the position error stays at the fix's
    centimetre and the covariance shrinks to it."""
    start = trot.initial_q
    manway = Manway(center=(start[0] + 4.0, start[1]))
    fix = ManwayFix(manway, 0.0, ManwayFixConfig(max_range_m=5.0))
    estimator, detector = StateEstimator(robot), ContactDetector(robot)
    estimator.reset(trot.initial_q)
    fused = 0
    for low, planned, truth in zip(trot.low, trot.planned, trot.truth, strict=True):
        reading = fix.measure(truth.q, truth.t)
        if reading is not None:
            fuse_manway_fix(estimator, reading, manway, 0.0)
            fused += 1
        detector.update(low, estimator.attitude.rotation, planned)
        estimate = estimator.update(low, detector.probability[:4])
    assert 70 <= fused <= 100  # 10 Hz, 10 % dropouts
    err = estimate.state.q[:2] - trot.truth[-1].q[:2]
    assert np.linalg.norm(err) <= 0.02
    assert estimator.position_std_m <= 0.02
    assert abs(math.remainder(estimator.yaw_rad - yaw_of(trot.truth[-1].q), 2 * math.pi)) <= (
        math.radians(1.0)
    )


def test_manway_fix_respects_its_field_of_view(robot, standing_q):
    fix = ManwayFix(Manway(center=(standing_q[0] - 1.0, standing_q[1])), 0.0)
    assert all(fix.measure(standing_q, 0.1 * k) is None for k in range(20))


def test_a_retargeted_fix_sees_the_new_manway_on_its_tray(standing_q):
    """A mission that moves to another tray matches the fix to that tray's manway: behind
    the robot the old one is unseen, the new one ahead is seen at its own height."""
    fix = ManwayFix(Manway(center=(standing_q[0] - 1.0, standing_q[1])), 0.0)
    ahead = Manway(center=(standing_q[0] + 1.0, standing_q[1] + 0.2))
    fix.retarget(ahead, -0.458)
    readings = [fix.measure(standing_q, 0.1 * k) for k in range(20)]
    seen = [r for r in readings if r is not None]
    assert len(seen) >= 12  # 10 % dropouts
    center = np.mean([r.center_base_m for r in seen], axis=0)
    np.testing.assert_allclose(center, [1.0, 0.2, -0.458 - standing_q[2]], atol=0.01)


def test_time_going_back_is_refused(trot, robot):
    estimator = StateEstimator(robot)
    estimator.update(trot.low[10], np.ones(4))
    with pytest.raises(ConfigError, match="back"):
        estimator.update(trot.low[5], np.ones(4))


@pytest.mark.parametrize(
    "make",
    [
        lambda: EstimatorConfig(kinematics_noise_m=0.0),
        lambda: EstimatorConfig(swing_inflation=float("nan")),
        lambda: ContactConfig(on_probability=0.2, off_probability=0.3),
        lambda: ContactConfig(prior_confidence=0.4),
        lambda: ManwayFixConfig(dropout_probability=1.5),
        lambda: ManwayFixConfig(rate_hz=0.0),
    ],
)
def test_bad_config_is_a_config_error(make):
    with pytest.raises(ConfigError):
        make()
