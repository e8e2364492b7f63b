"""Scenarios: shift names, the shift schedule, scenario draws and randomization."""

from __future__ import annotations

import numpy as np
import pytest

from ddct_gym.params import DDCTParams
from ddct_gym.scenarios import (
    DOWNSHIFTS,
    SHIFTS,
    UPSHIFTS,
    Randomization,
    ScenarioDistribution,
    parse_shift,
    scenario_dicts,
    schedule_speed_kmh,
)

P = DDCTParams()
# The shift schedule (paper Fig. 6): upshift k -> k+1 and downshift k+1 -> k speeds (km/h) = offset + slope * pedal
UP_LINES = {"1-2": (11.5, 20), "2-3": (20, 35), "3-4": (30, 45), "4-5": (40, 55), "5-6": (50, 60)}
DOWN_LINES = {"2-1": (5, 7), "3-2": (14, 25), "4-3": (22, 35), "5-4": (30, 45), "6-5": (40, 50)}


def test_paper_cases_on_the_schedule():
    assert schedule_speed_kmh("1-2", 0.3) == 17.5
    assert schedule_speed_kmh("2-1", 0.3) == 7.1


@pytest.mark.parametrize("pedal", [0.0, 0.45, 1.0])
def test_schedule_lines(pedal):
    for name, (offset, slope) in {**UP_LINES, **DOWN_LINES}.items():
        assert schedule_speed_kmh(name, pedal) == pytest.approx(offset + slope * pedal, abs=1e-12), name
    # hysteresis: each upshift happens at a higher speed than the downshift between the same gears
    for k in range(1, 6):
        assert schedule_speed_kmh(f"{k}-{k + 1}", pedal) > schedule_speed_kmh(f"{k + 1}-{k}", pedal)


def test_shift_names_and_clutches():
    assert SHIFTS == UPSHIFTS + DOWNSHIFTS and len(set(SHIFTS)) == 10
    for name in SHIFTS:
        s = parse_shift(name)
        assert abs(s.new_gear - s.old_gear) == 1 and s.upshift == (name in UPSHIFTS)
        # odd gears on CL1, even on CL2; the old gear's clutch is the off-going one
        assert s.old_clutch == (1 if s.old_gear % 2 else 2) and s.new_clutch == 3 - s.old_clutch
        assert s.odd_gear % 2 == 1 and s.even_gear % 2 == 0
        assert {s.odd_gear, s.even_gear} == {s.old_gear, s.new_gear}
    for bad in ("1-3", "0-1", "6-7", "12", "", "2 -1"):
        with pytest.raises(ValueError, match="unknown shift"):
            parse_shift(bad)


def test_draws_follow_the_distribution():
    dist = ScenarioDistribution(shifts=("2-3", "5-4"), pedal_range=(0.25, 0.5))
    rng = np.random.default_rng(0)
    scen = [dist.draw(rng, P) for _ in range(200)]
    assert {s.shift for s in scen} == {"2-3", "5-4"}
    pedals = np.array([s.pedal for s in scen])
    assert pedals.min() >= 0.25 and pedals.max() <= 0.5 and pedals.std() > 0.05
    for s in scen:
        assert s.speed_kmh == schedule_speed_kmh(s.shift, s.pedal)
        assert s.params is P and s.grade == P.road_grade  # no randomization: the nominal params
    all_shifts = ScenarioDistribution()
    counts = {name: 0 for name in SHIFTS}
    for _ in range(500):
        counts[all_shifts.draw(rng, P).shift] += 1
    assert min(counts.values()) > 20, counts  # uniform over all ten


def test_power_off_share_releases_the_pedal_and_keeps_the_stream():
    plain, released = ScenarioDistribution(pedal_range=(0.5, 1.0)), ScenarioDistribution(pedal_range=(0.5, 1.0),
                                                                                          power_off_share=0.25)
    a, b, c = (np.random.default_rng(5) for _ in range(3))
    pedals = np.array([released.draw(a, P).pedal for _ in range(2000)])
    zero = pedals == 0.0
    assert 0.22 < zero.mean() < 0.28
    assert pedals[~zero].min() >= 0.5 and pedals[~zero].max() <= 1.0
    assert abs(np.mean(pedals[~zero]) - 0.75) < 0.02  # the rest stays uniform over the range
    for _ in range(2000):  # one uniform number per pedal either way: the streams stay aligned
        plain.draw(b, P)
    assert a.random() == b.random()
    # share 0 is the plain distribution, draw for draw
    assert [ScenarioDistribution(power_off_share=0.0).draw(c, P).pedal for _ in range(50)] == \
        [ScenarioDistribution().draw(d, P).pedal for d in [np.random.default_rng(5)] for _ in range(50)]
    for bad in (-0.1, 1.5, float("nan"), "half"):
        with pytest.raises(ValueError, match="power_off_share"):
            ScenarioDistribution(power_off_share=bad)


def test_options_override_the_draw_and_keep_the_stream_aligned():
    dist = ScenarioDistribution(randomization=Randomization())
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    s = dist.draw(a, P, {"shift": "4-3", "speed_kmh": 33.0, "pedal": 0.7, "grade": 0.01,
                         "params": {"vehicle_mass": 1800.0, "mu_kinetic": 0.31, "mu_static": 0.33}})
    assert (s.shift, s.speed_kmh, s.pedal, s.grade) == ("4-3", 33.0, 0.7, 0.01)
    assert (s.params.vehicle_mass, s.params.mu_kinetic, s.params.mu_static) == (1800.0, 0.31, 0.33)
    dist.draw(b, P)  # the same five numbers are drawn whatever the options say
    assert a.random() == b.random()


def test_default_randomization_draws_static_friction_above_kinetic():
    rnd = Randomization()
    assert rnd.mu_static_ratio == (1.0, 1.25) and rnd.extended
    rng = np.random.default_rng(2)
    scen = [ScenarioDistribution(randomization=rnd).draw(rng, P) for _ in range(300)]
    ratio = np.array([s.params.mu_static / s.params.mu_kinetic for s in scen])
    assert ratio.min() >= 1.0 and ratio.max() <= 1.25 and np.ptp(ratio) > 0.2


def test_speed_spread_scatters_the_speed_around_the_schedule_and_draws_one_number_more():
    dist = ScenarioDistribution(randomization=Randomization(), speed_spread=0.1)
    rng = np.random.default_rng(4)
    scen = [dist.draw(rng, P) for _ in range(400)]
    factor = np.array([s.speed_kmh / schedule_speed_kmh(s.shift, s.pedal) for s in scen])
    assert factor.min() >= 0.9 and factor.max() <= 1.1 and np.ptp(factor) > 0.18
    assert abs(np.mean(factor) - 1.0) < 0.01
    # the spread's number comes after the randomization's twelve, so the car stays what it was
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    spread, plain = dist.draw(a, P), ScenarioDistribution(randomization=Randomization()).draw(b, P)
    assert spread.params == plain.params and spread.pedal == plain.pedal and spread.shift == plain.shift
    b.random()
    assert a.random() == b.random()
    # off, the speed is the schedule's and nothing more is drawn
    c, d = np.random.default_rng(9), np.random.default_rng(9)
    off = ScenarioDistribution().draw(c, P)
    assert off.speed_kmh == schedule_speed_kmh(off.shift, off.pedal)
    d.random(5)
    assert c.random() == d.random()
    # a given speed is never drawn over
    assert dist.draw(rng, P, {"shift": "2-3", "speed_kmh": 40.0}).speed_kmh == 40.0
    for bad in (-0.1, 0.6, float("nan"), "x"):
        with pytest.raises(ValueError, match="speed_spread"):
            ScenarioDistribution(speed_spread=bad)


def test_randomization_ranges_and_one_friction_factor():
    rnd = Randomization(mu_static_ratio=None)
    nominal = P.replace(mu_static=0.36)  # mu_static / mu_kinetic = 1.2
    dist = ScenarioDistribution(randomization=rnd)
    rng = np.random.default_rng(1)
    scen = [dist.draw(rng, nominal) for _ in range(300)]
    mass = np.array([s.params.vehicle_mass for s in scen]) / nominal.vehicle_mass
    mu_k = np.array([s.params.mu_kinetic for s in scen]) / nominal.mu_kinetic
    mu_s = np.array([s.params.mu_static for s in scen]) / nominal.mu_static
    grade = np.array([s.grade for s in scen])
    assert rnd.mass[0] <= mass.min() and mass.max() <= rnd.mass[1] and np.ptp(mass) > 0.2
    assert rnd.mu_kinetic[0] <= mu_k.min() and mu_k.max() <= rnd.mu_kinetic[1] and np.ptp(mu_k) > 0.3
    np.testing.assert_allclose(mu_s, mu_k, rtol=1e-12)  # one factor for both
    assert rnd.grade[0] <= grade.min() and grade.max() <= rnd.grade[1] and np.ptp(grade) > 0.1
    assert all(s.grade == s.params.road_grade for s in scen)
    # the three draws are independent of each other
    assert abs(np.corrcoef(mass, mu_k)[0, 1]) < 0.2 and abs(np.corrcoef(mass, grade)[0, 1]) < 0.2
    # a parameter given in the options is not randomized
    s = dist.draw(rng, nominal, {"params": {"vehicle_mass": 1234.0}})
    assert s.params.vehicle_mass == 1234.0 and s.params.mu_kinetic != nominal.mu_kinetic


def test_distribution_and_randomization_validation():
    with pytest.raises(ValueError, match="empty"):
        ScenarioDistribution(shifts=())
    with pytest.raises(ValueError, match="unknown shift"):
        ScenarioDistribution(shifts=("1-2", "3-1"))
    for bad in ((-0.1, 0.5), (0.6, 0.5), (0.0, 1.1)):
        with pytest.raises(ValueError, match="pedal_range"):
            ScenarioDistribution(pedal_range=bad)
    with pytest.raises(ValueError, match="mass"):
        Randomization(mass=(1.1, 0.9))
    with pytest.raises(ValueError, match="> 0"):
        Randomization(mu_kinetic=(0.0, 1.2))


def test_scenario_dicts_cover_every_shift_and_pedal():
    dicts = scenario_dicts()
    assert len(dicts) == 40
    assert {(d["shift"], d["pedal"]) for d in dicts} == {(s, p) for s in SHIFTS for p in (0.0, 0.3, 0.6, 0.9)}
