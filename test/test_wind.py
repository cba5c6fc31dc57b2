"""Wind models: the paper's onset wind and a discrete gust."""

import math

import numpy as np
import pytest

from nsb_transport.wind import ConstantWind, DiscreteGust, NoWind, WindSum, sample_wind


def test_paper_wind_switches_on_at_150_s_toward_minus_x_minus_y():
    wind = ConstantWind.toward((-1.0, -1.0, 0.0), 8.5, start_s=150.0)
    assert np.allclose(wind.velocity_enu(149.999), 0.0)
    v = wind.velocity_enu(150.0)
    assert math.isclose(float(np.linalg.norm(v)), 8.5, rel_tol=1e-12)
    assert v[0] < 0.0 and v[1] < 0.0 and v[2] == 0.0
    assert math.isclose(v[0], v[1])


def test_wind_ends_at_end_time():
    wind = ConstantWind((3.0, 0.0, 0.0), start_s=1.0, end_s=2.0)
    assert wind.velocity_enu(1.5)[0] == 3.0
    assert np.allclose(wind.velocity_enu(2.0), 0.0)


def test_gust_peaks_half_way_and_adds_to_mean_wind():
    gust = DiscreteGust((0.0, 4.0, 0.0), start_s=10.0, duration_s=2.0)
    total = WindSum((ConstantWind((1.0, 0.0, 0.0)), gust, NoWind()))
    assert np.allclose(total.velocity_enu(11.0), [1.0, 4.0, 0.0])
    assert np.allclose(total.velocity_enu(9.0), [1.0, 0.0, 0.0])
    # The 1 - cos shape: a quarter of the way in, half the peak.
    assert math.isclose(gust.velocity_enu(10.5)[1], 2.0, rel_tol=1e-12)


@pytest.mark.parametrize(
    "make",
    [
        lambda: ConstantWind((1.0, 2.0)),
        lambda: ConstantWind((1.0, 0.0, 0.0), start_s=5.0, end_s=5.0),
        lambda: ConstantWind.toward((0.0, 0.0, 0.0), 3.0),
        lambda: DiscreteGust((1.0, 0.0, 0.0), start_s=0.0, duration_s=0.0),
    ],
)
def test_bad_wind_parameters_are_rejected(make):
    with pytest.raises(ValueError):
        make()


def test_vectorised_samples_equal_the_pointwise_model():
    times = np.linspace(0.0, 20.0, 2001)
    model = WindSum(
        (ConstantWind((1.0, -2.0, 0.0), start_s=5.0, end_s=15.0), DiscreteGust((0.0, 3.0, 1.0), 8.0, 4.0))
    )
    series = sample_wind(model, times)
    pointwise = np.array([model.velocity_enu(t) for t in times])
    assert np.allclose(series, pointwise, rtol=0.0, atol=1e-12)
    assert np.array_equal(sample_wind(NoWind(), times), np.zeros((times.size, 3)))


def test_testbed_winds_are_the_model_at_every_step_across_blocks_and_model_changes():
    from nsb_transport.bench import regular_polygon
    from nsb_transport.sim.testbed import WIND_BLOCK_STEPS, Testbed

    dt = 0.001
    gust = DiscreteGust((0.0, 6.0, 0.0), start_s=0.9, duration_s=0.3)  # across the first block's end
    tb = Testbed.hovering(regular_polygon(2, 4.0, 15.0), carry_payload=False, wind=gust)
    while tb._step_count < 2 * WIND_BLOCK_STEPS:
        expected = sample_wind(tb.wind, (tb._step_count + np.arange(7)) * dt)
        np.testing.assert_array_equal(tb._winds(7), expected)
        tb.step(n_steps=7)
        if tb._step_count > 1500 and isinstance(tb.wind, DiscreteGust):
            tb.wind = ConstantWind.toward((1.0, 0.0, 0.0), 3.0)  # takes effect at once
    np.testing.assert_array_equal(tb._winds(3), np.tile([3.0, 0.0, 0.0], (3, 1)))
