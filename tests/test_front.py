"""The per-shift front against a hand computation on a two-shift suite."""

import numpy as np
import pytest

from baselines.front import per_shift_front, per_shift_savings, summary
from ddct_gym import suites


def test_per_shift_saving_equals_a_hand_computation():
    # three controller settings on two shifts: (peak jerk, friction work) per setting and shift
    sweep_jerk = np.array([[2.0, 6.0], [4.0, 8.0], [8.0, 12.0]])
    sweep_work = np.array([[1000.0, 3000.0], [800.0, 2000.0], [600.0, 1800.0]])
    jerk, work = np.array([5.0, 20.0]), np.array([630.0, 1890.0])
    # shift 0: J = 5 lies between 4 (800 J) and 8 (600 J): 800 - (1/4) * 200 = 750 J, saving 1 - 630/750 = 0.16
    # shift 1: J = 20 is beyond the sweep's top (12 m/s^3): its end, 1800 J, saving 1 - 1890/1800 = -0.05
    np.testing.assert_allclose(per_shift_front(jerk, sweep_jerk, sweep_work), [750.0, 1800.0])
    savings = per_shift_savings(jerk, work, sweep_jerk, sweep_work)
    np.testing.assert_allclose(savings, [0.16, -0.05])
    assert summary(savings) == pytest.approx({"per_shift_saving_mean": 0.055, "per_shift_saving_median": 0.055,
                                              "at_or_below_own_front": 0.5})


def test_sweep_points_in_any_order_and_shape_errors():
    sweep_jerk = np.array([[8.0], [2.0], [4.0]])
    sweep_work = np.array([[600.0], [1000.0], [800.0]])
    np.testing.assert_allclose(per_shift_front(np.array([3.0]), sweep_jerk, sweep_work), [900.0])
    with pytest.raises(ValueError, match="sweep"):
        per_shift_front(np.array([3.0, 4.0]), sweep_jerk, sweep_work)


def test_hard_shifts_names_the_breakaway_shift_and_not_the_easy_one():
    """A power-on 4-3 downshift at pedal 0.9 with mu_static 26 % above mu_kinetic stays above
    10 m/s^3 at every time_scale; with mu_static = mu_kinetic the controller brings it below."""
    from analysis import hard_shifts

    scenarios = [suites.load("standard")[0], suites.load("robust_wide")[111]]
    hard, lowest = hard_shifts.hard_shifts(scenarios, [])
    assert hard.tolist() == [1] and lowest[0] > 10.0
    flat = hard_shifts.static_as_kinetic([scenarios[1]])
    assert flat[0]["params"]["mu_static"] == flat[0]["params"]["mu_kinetic"] < scenarios[1]["params"]["mu_static"]
    assert hard_shifts.lowest_peaks(hard_shifts.sweep_specs(), flat)[0] < 10.0
