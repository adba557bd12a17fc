"""The Crazyflie plant against the firmware's real flight log (tools/param_est/data_1901.csv)."""

import numpy as np
import pytest

from psta.crazyflie import flight_data as fd
from psta.crazyflie import params as cf
from psta.crazyflie.firmware import FirmwareUnavailableError


@pytest.fixture(scope="module")
def log():
    try:
        return fd.load()
    except FirmwareUnavailableError as exc:
        pytest.skip(str(exc))


def test_legacy_distribution_matches_the_firmware_formula():
    # GIVEN thrust 30000, roll 1000, pitch -400, yaw 50  THEN m1 = T - r/2 + p/2 + y, ...
    m = fd.motor_commands(np.array([[30000.0, 1000.0, -400.0, 50.0]]))[0]
    assert m.tolist() == [30000 - 500 - 200 + 50, 30000 - 500 + 200 - 50,
                          30000 + 500 + 200 + 50, 30000 + 500 - 200 - 50]


def test_a_perfect_prediction_scores_one_and_a_scaled_one_its_gain():
    x = np.sin(np.linspace(0, 20, 500))
    assert fd.score(x, x).r2 == pytest.approx(1.0)
    s = fd.score(x, 2 * x + 3)  # offset removed, gain 2
    assert s.gain == pytest.approx(2.0) and s.r2_gain == pytest.approx(1.0)


def test_log_is_on_the_500_hz_grid_and_mostly_airborne_away_from_gaps(log):
    assert np.allclose(np.diff(log.t), fd.SAMPLE_S)
    assert np.mean((log.commands[:, 0] > fd.AIRBORNE_THRUST) & log.valid) > 0.5


def test_plant_predicts_roll_and_pitch_accelerations(log):
    # the preset's inertia, thrust map, geometry and motor lag explain most of the measured
    # roll and pitch acceleration, with an effectiveness within 25 % of the model's
    roll, pitch, _, _ = fd.check(log, cf.MOTOR_TIME_CONSTANT_S)
    for axis in (roll, pitch):
        assert axis.r2 > 0.6
        assert 0.75 < axis.gain < 1.25


def test_fitted_lag_is_the_presets_and_beats_drone_models_lag(log):
    fitted = fd.fit_lag(log, taus=np.arange(0.04, 0.1005, 0.01))
    assert abs(fitted - cf.MOTOR_TIME_CONSTANT_S) <= 0.01
    ours = fd.check(log, cf.MOTOR_TIME_CONSTANT_S)
    theirs = fd.check(log, 1.0 / cf.THRUST_DYN_COEF_1_S)
    assert ours[0].r2 > theirs[0].r2 + 0.05 and ours[1].r2 > theirs[1].r2 + 0.05
