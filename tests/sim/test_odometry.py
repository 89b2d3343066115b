import math
from dataclasses import replace

import numpy as np
import pytest
from corridornav.design import OdometryModel
from corridornav.sim import Odometry
from corridornav.sim.odometry import N_DRAWS, SLIP_MAX


def test_ground_factors_match_the_model(pioneer):
    rng = np.random.default_rng(11)
    model = OdometryModel(wheel_noise=0.01, radius_error=0.004, track_error=0.01, slip_prob=0.02)
    robot = replace(pioneer, odometry=model)
    n = 200_000
    odo = Odometry(robot, n)
    draws = np.column_stack([rng.standard_normal((n, 2)), rng.random((n, 4))])
    assert draws.shape[1] == N_DRAWS
    g = odo.ground_factors(draws)
    # reported / true travel = 1 / g; without slip its mean is (1 - e) left, (1 + e) right (to first order)
    nominal = np.array([1 / (1 - model.radius_error), 1 / (1 + model.radius_error)])
    # slips lose U(0, SLIP_MAX) of the travel with probability slip_prob: the mean loss is p * SLIP_MAX / 2,
    # and a loss of more than 20 % happens with probability p * (1 - 0.2 / SLIP_MAX)
    loss = 1 - np.mean(g, axis=0) / nominal
    assert np.allclose(loss, model.slip_prob * SLIP_MAX / 2, atol=4 * model.wheel_noise / math.sqrt(n) + 3e-4)
    big = np.mean(g < 0.8 * nominal, axis=0)
    p_big = model.slip_prob * (1 - 0.2 / SLIP_MAX)
    assert np.all(np.abs(big - p_big) < 5 * math.sqrt(p_big / n))
    no_slip = draws[:, 2:4] >= model.slip_prob
    for w, sign in ((0, -1), (1, +1)):
        gw = g[no_slip[:, w], w]
        mean_true_over_nominal = 1 / (1 + sign * model.radius_error)
        assert np.mean(gw) == pytest.approx(mean_true_over_nominal, abs=4 * model.wheel_noise / math.sqrt(len(gw)))
        assert np.std(gw) / mean_true_over_nominal == pytest.approx(model.wheel_noise, rel=0.02)
    assert odo.true_track == pytest.approx(robot.track_width / (1 + model.track_error))


def test_encoder_quantisation_and_report(pioneer):
    odo = Odometry(pioneer, 2)
    tick = 2 * math.pi * pioneer.wheel_radius / pioneer.odometry.ticks_per_rev
    travel = np.array([[0.0301, -0.0150], [0.02, 0.02]])
    total = np.zeros((2, 2))
    for _ in range(50):
        total += odo.report(travel, 0.1) * 0.1
    # the reported travel is whole ticks and never more than one tick from the true rotation
    np.testing.assert_allclose(total / tick, np.round(total / tick), atol=1e-6)
    assert np.all(np.abs(total - 50 * travel) <= tick + 1e-12)
    perfect = Odometry(pioneer, 2, enabled=False)
    np.testing.assert_array_equal(perfect.report(travel, 0.1), travel / 0.1)
    np.testing.assert_array_equal(perfect.ground_factors(np.zeros((2, N_DRAWS))), np.ones((2, 2)))


def test_odometry_drift_in_a_run_follows_the_systematic_error(pioneer, paper):
    """Straight run with perfect sonar: the heading the encoders integrate drifts from the truth as the
    radius error predicts (right wheel over-read -> odometry believes the robot turned left more)."""
    from corridornav.sim import SimOptions, SonarOptions, simulate

    model = OdometryModel(wheel_noise=0.0, radius_error=0.01, track_error=0.0, slip_prob=0.0)
    robot = replace(pioneer, odometry=model)
    res = simulate("paper-corridor-clear", robot, paper, seed=0, duration=20.0,
                   options=SimOptions(sonar=SonarOptions.ideal(), odometry_errors=True, accel_limits=True))
    enc = res.odometry[1:]
    w_enc = (enc[:, 1] - enc[:, 0]) / robot.track_width
    dth_true = np.diff(np.unwrap(res.pose[:, 2]))
    dth_enc = w_enc * robot.dt
    v = 0.5 * (enc[:, 0] + enc[:, 1])
    # ground: right wheel r/(1+e), left r/(1-e): enc_R - enc_L over-reads the turn by ~2 e v / b
    predicted = 2 * model.radius_error * v * robot.dt / robot.track_width
    # per period the encoders' quantisation (one tick ~ 5e-5 m) blurs it; summed over the run it must agree
    tick_turn = 2 * (2 * np.pi * robot.wheel_radius / robot.odometry.ticks_per_rev) / robot.track_width
    assert np.all(np.abs(dth_enc - dth_true - predicted) <= tick_turn + 1e-9)
    assert np.sum(dth_enc - dth_true) == pytest.approx(np.sum(predicted), rel=0.02, abs=2 * tick_turn)
