"""sim.perception.sensor: the seeded depth-noise model."""

from __future__ import annotations

import numpy as np
import pytest

from sim.perception.sensor import SensorError, SensorModel


def _frame() -> np.ndarray:
    d = np.full((120, 160), 1.0)
    d[40:80, 60:100] = 0.7  # a box in front: edges around it
    d[:10] = 50.0  # far background
    return d


def test_clean_sensor_changes_nothing_but_out_of_range():
    d = _frame()
    out = SensorModel.with_noise(0.0).apply(d, np.random.default_rng(0))
    np.testing.assert_array_equal(out[10:], d[10:])
    assert np.isinf(out[:10]).all()


def test_noise_is_seeded_and_grows_with_depth_squared():
    sensor = SensorModel(dropout=0.0, edge_dropout=0.0)
    a = sensor.apply(_frame(), np.random.default_rng(7))
    b = sensor.apply(_frame(), np.random.default_rng(7))
    c = sensor.apply(_frame(), np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    at_1m = (a - 1.0)[20:40, :]
    at_07 = (a - 0.7)[45:75, 65:95]
    assert at_1m.std() == pytest.approx(0.002, rel=0.1)
    assert at_07.std() == pytest.approx(0.002 * 0.49, rel=0.15)


def test_dropout_and_edge_dropout():
    out = SensorModel(sigma0=0.0, edge_dropout=0.0).apply(_frame(), np.random.default_rng(1))
    assert (out == 0).mean() == pytest.approx(0.01, abs=0.004)
    edges = SensorModel(sigma0=0.0, dropout=0.0, edge_dropout=1.0).apply(
        _frame(), np.random.default_rng(1)
    )
    lost = edges == 0
    assert lost[40, 70] and lost[39, 70] and lost[60, 59]  # both sides of the box's edges
    assert not lost[60, 80] and not lost[20, 20]  # not inside surfaces


def test_bad_parameters_are_named():
    with pytest.raises(SensorError, match=r"sensor dropout must be a number in \[0.0, 0.99\]"):
        SensorModel(dropout=1.5)
    with pytest.raises(SensorError, match="sensor sigma0"):
        SensorModel(sigma0=-1.0)
