"""Domain randomization: the default distribution unchanged, the wide one's factors (each in its
range, drawn per sub-env in the single env's order, acting on the physics as documented), the
robust_wide suite and the held-out suites of either distribution."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gymnasium.utils import seeding
from test_env import _vector_vs_singles, act

from ddct_gym import observation as ob
from ddct_gym import suites
from ddct_gym.engine import EngineMap
from ddct_gym.env import DDCTShiftEnv, DDCTShiftVectorEnv
from ddct_gym.params import DDCTParams
from ddct_gym.scenarios import EXTRA_FACTORS, SHIFTS, WIDE, Randomization, ScenarioDistribution, schedule_speed_kmh

P = DDCTParams()
CASE_12 = {"shift": "1-2", "pedal": 0.3}


def _old_default_draw(seed: int) -> tuple:
    """The draw of the randomization of mass, friction and grade with one friction factor for
    both coefficients, written out: five uniform numbers (shift, pedal, mass, mu, grade)."""
    rng = seeding.np_random(seed)[0]
    u = rng.random(5)
    shift = SHIFTS[min(int(u[0] * 10), 9)]
    pedal = 0.0 + u[1] * (1.0 - 0.0)
    mu = 0.8 + u[3] * (1.2 - 0.8)
    return (shift, pedal, schedule_speed_kmh(shift, pedal), P.vehicle_mass * (0.85 + u[2] * (1.15 - 0.85)),
            P.mu_kinetic * mu, P.mu_static * mu, -0.05 + u[4] * (0.08 - -0.05), rng.random())


def test_randomization_of_mass_friction_and_grade_is_drawn_as_written_out():
    default = Randomization(mass=(0.85, 1.15), mu_kinetic=(0.8, 1.2), grade=(-0.05, 0.08), mu_static_ratio=(1.0, 1.25))
    assert Randomization() == default and Randomization().extended
    assert all(getattr(Randomization(), f) is None for f in EXTRA_FACTORS if f != "mu_static_ratio")
    one_factor = Randomization(mu_static_ratio=None)
    assert not one_factor.extended and all(getattr(one_factor, f) is None for f in EXTRA_FACTORS)
    env = DDCTShiftEnv(randomize=one_factor)
    for seed in range(30):
        env.reset(seed=seed)
        s = env.core.scenarios[0]
        p = s.params
        got = (s.shift, s.pedal, s.speed_kmh, p.vehicle_mass, p.mu_kinetic, p.mu_static, s.grade,
               env.np_random.random())
        assert got == _old_default_draw(seed)  # bit for bit, and five numbers drawn, no more
        assert (p.friction_radius_cl1, p.friction_radius_cl2, p.engine_torque_factor) == \
            (P.friction_radius_cl1, P.friction_radius_cl2, 1.0)
        assert s.actuators == {} and s.obs_noise is None


def test_wide_turns_every_factor_on():
    assert Randomization.wide() == WIDE and WIDE.extended
    assert all(getattr(WIDE, f) is not None for f in ("mass", "mu_kinetic", "grade", *EXTRA_FACTORS))
    assert (WIDE.mass, WIDE.mu_kinetic, WIDE.grade) == (Randomization().mass, Randomization().mu_kinetic,
                                                        Randomization().grade)
    assert WIDE.mu_static_ratio == (1.0, 1.3) and WIDE.friction_radius == (0.95, 1.05)
    assert WIDE.engine_torque == (0.9, 1.1)


def _wide_values(env: DDCTShiftEnv | DDCTShiftVectorEnv, i: int) -> dict[str, float]:
    s = env.core.scenarios[i]
    p = s.params
    return {"mass": p.vehicle_mass / P.vehicle_mass, "mu_kinetic": p.mu_kinetic / P.mu_kinetic,
            "grade": s.grade, "mu_static_ratio": p.mu_static / p.mu_kinetic,
            "friction_radius_cl1": p.friction_radius_cl1 / P.friction_radius_cl1,
            "friction_radius_cl2": p.friction_radius_cl2 / P.friction_radius_cl2,
            "engine_torque": p.engine_torque_factor, "clutch_time_constant": s.actuators["clutch_time_constant"],
            "clutch_rate_limit": s.actuators["clutch_rate_limit"], "obs_noise": s.obs_noise}


RANGE_OF = {"friction_radius_cl1": "friction_radius", "friction_radius_cl2": "friction_radius"}
ORDER = ("mu_static_ratio", "friction_radius_cl1", "friction_radius_cl2", "engine_torque", "clutch_time_constant",
         "clutch_rate_limit", "obs_noise")


def test_wide_draws_cover_their_ranges_independently():
    venv = DDCTShiftVectorEnv(400, randomize="wide")
    venv.reset(seed=11)
    values = {k: np.array([_wide_values(venv, i)[k] for i in range(400)]) for k in _wide_values(venv, 0)}
    for name, v in values.items():
        lo, hi = getattr(WIDE, RANGE_OF.get(name, name))
        assert lo <= v.min() and v.max() <= hi + 1e-12 * abs(hi), name
        assert np.ptp(v) > 0.8 * (hi - lo), name  # spread over the range
    assert (values["mu_static_ratio"] >= 1.0).all()
    names = list(values)
    corr = np.corrcoef(np.stack([values[k] for k in names]))
    off = np.abs(corr - np.eye(len(names)))
    assert off.max() < 0.2, (names, off.max())  # independent, the two friction radii too


@pytest.mark.parametrize("factor", ORDER)
def test_each_wide_factor_is_drawn_per_sub_env_in_the_single_envs_order(factor):
    """Sub-env i of the vector env draws the factor from its own generator (seed + i), right
    after the five scenario numbers, at the factor's place among the seven extra draws, as a
    single env seeded seed + i does."""
    n, seed = 4, 50
    venv = DDCTShiftVectorEnv(n, randomize="wide")
    venv.reset(seed=seed)
    lo, hi = getattr(WIDE, RANGE_OF.get(factor, factor))
    for i in range(n):
        single = DDCTShiftEnv(randomize="wide")
        single.reset(seed=seed + i)
        rng = seeding.np_random(seed + i)[0]
        rng.random(5)
        expected = lo + rng.random(7)[ORDER.index(factor)] * (hi - lo)
        assert _wide_values(venv, i)[factor] == _wide_values(single, 0)[factor] == pytest.approx(expected, rel=1e-12)
    assert len({_wide_values(venv, i)[factor] for i in range(n)}) == n  # each sub-env its own draw


def test_vector_equals_singles_with_the_wide_randomization():
    _vector_vs_singles(4, 300, {"randomize": "wide"}, None, [None] * 4, policy_seed=4)


def test_vector_equals_singles_with_the_wide_randomization_delta_mode():
    _vector_vs_singles(3, [8, 1, 30], {"randomize": "wide", "action_mode": "delta"}, None, [None] * 3, steps=420,
                       policy_seed=5)


def test_options_win_over_the_draw_and_keep_the_stream_aligned():
    dist = ScenarioDistribution(randomization=WIDE)
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    options = {**CASE_12, "grade": 0.01, "obs_noise": 0.0,
               "actuators": {"clutch_time_constant": 0.0, "clutch_rate_limit": None},
               "params": {"friction_radius_cl1": 0.1, "engine_torque_factor": 1.0, "mu_kinetic": 0.3,
                          "mu_static": 0.33}}
    s = dist.draw(a, P, options)
    assert (s.grade, s.obs_noise, dict(s.actuators)) == (0.01, 0.0, {"clutch_time_constant": 0.0,
                                                                      "clutch_rate_limit": None})
    assert (s.params.friction_radius_cl1, s.params.engine_torque_factor, s.params.mu_static) == (0.1, 1.0, 0.33)
    assert s.params.friction_radius_cl2 != P.friction_radius_cl2  # not given: drawn
    dist.draw(b, P)
    assert a.random() == b.random()  # twelve numbers, whatever the options say


def test_engine_torque_error_is_true_torque_not_the_estimate():
    env = DDCTShiftEnv()
    for factor in (0.9, 1.0, 1.1):
        obs, info = env.reset(seed=0, options={"shift": "2-3", "pedal": 0.6,
                                               "params": {"engine_torque_factor": factor}})
        for _ in range(5):
            obs, _, _, _, info = env.step(env.initial_action())
        map_torque = EngineMap(P).torque(np.array([info["omega_e"]]), np.array([info["throttle"]]))[0]
        assert info["T_e"] == pytest.approx(factor * map_torque, rel=1e-6)  # the engine delivers factor x map
        assert obs[ob.INDEX["T_e_est"]] * 200.0 == pytest.approx(map_torque, rel=1e-5)  # the estimate: the map
    # in the shift frame too
    env = DDCTShiftEnv(action_mode="shift")
    obs, info = env.reset(seed=0, options={"shift": "2-3", "pedal": 0.6, "params": {"engine_torque_factor": 1.1}})
    assert obs[ob.SHIFT_INDEX["T_e_est"]] * 200.0 == pytest.approx(info["T_e"] / 1.1, rel=1e-5)


def test_a_stronger_engine_accelerates_more():
    accel = []
    for factor in (0.9, 1.1):
        _, info = DDCTShiftEnv().reset(seed=0, options={"shift": "2-3", "pedal": 0.8,
                                                        "params": {"engine_torque_factor": factor}})
        accel.append(info["accel"])
    assert accel[1] > accel[0] > 0


def test_friction_radius_and_static_ratio_set_the_clutch_capacity():
    # the reset clamp is 1.3 x the carried torque at mu_kinetic: a larger radius needs less force
    forces = []
    for radius in (0.092, 0.102):
        _, info = DDCTShiftEnv().reset(seed=0, options={**CASE_12, "params": {"friction_radius_cl1": radius}})
        forces.append(info["F1"])
        assert info["F1"] * P.n_surfaces * P.mu_kinetic * radius == pytest.approx(1.3 * abs(info["T_cl1"]), rel=1e-9)
    assert forces[0] > forces[1]
    # a clutch opened until it slips: higher static friction holds down to a lower force
    holds = []
    for ratio in (1.0, 1.3):
        env = DDCTShiftEnv()
        _, info = env.reset(seed=0, options={**CASE_12, "params": {"mu_static": P.mu_kinetic * ratio}})
        f = info["F1"]
        while env.step(act(f, 0.0, 0.3))[4]["lock"] == 1 and f > 0:
            f -= 20.0
        holds.append(f)
    assert holds[1] < holds[0]


def test_episode_actuators_lag_and_limit_the_force():
    env = DDCTShiftEnv()
    for options, first in (({}, 3000.0), ({"actuators": {"clutch_rate_limit": 5e4}}, 500.0)):
        _, info = env.reset(seed=0, options={**CASE_12, **options})
        info = env.step(act(info["F1"], 3000.0, 0.3))[4]
        assert info["F2"] == pytest.approx(first, rel=1e-9)
    _, info = env.reset(seed=0, options={**CASE_12, "actuators": {"clutch_time_constant": 0.02}})
    info = env.step(act(info["F1"], 3000.0, 0.3))[4]
    assert info["F2"] == pytest.approx(3000.0 * (1 - np.exp(-0.01 / 0.02)), rel=1e-9)
    # per sub-env: one limited, one not
    venv = DDCTShiftVectorEnv(2)
    _, info = venv.reset(seed=0, options={"scenarios": [{**CASE_12, "actuators": {"clutch_rate_limit": 5e4}},
                                                        CASE_12]})
    info = venv.step(np.stack([act(info["F1"][i], 3000.0, 0.3) for i in range(2)]))[4]
    np.testing.assert_allclose(info["F2"], [500.0, 3000.0], rtol=1e-9)


def test_episode_sensor_noise():
    quiet = DDCTShiftEnv()
    clean, _ = quiet.reset(seed=0, options=CASE_12)
    noisy_env = DDCTShiftEnv()
    noisy, _ = noisy_env.reset(seed=0, options={**CASE_12, "obs_noise": 0.01})
    diff = noisy - clean
    assert np.abs(diff[ob.MEASURED]).max() > 0 and np.abs(diff[ob.MEASURED]).max() < 0.05
    assert np.array_equal(np.delete(noisy, ob.MEASURED), np.delete(clean, ob.MEASURED))
    # an episode without noise on an env with noise
    env = DDCTShiftEnv(obs_noise=0.02)
    obs, _ = env.reset(seed=0, options={**CASE_12, "obs_noise": 0.0})
    np.testing.assert_array_equal(obs, clean)


def test_randomization_validation_names_the_factor():
    for kwargs, name in (({"mass": (1.1, 0.9)}, "mass"), ({"mu_kinetic": (0.0, 1.2)}, "mu_kinetic"),
                         ({"mu_static_ratio": (0.9, 1.1)}, "mu_static_ratio"),
                         ({"friction_radius": (float("nan"), 1.0)}, "friction_radius"),
                         ({"engine_torque": 1.1}, "engine_torque"),
                         ({"clutch_time_constant": (-0.01, 0.0)}, "clutch_time_constant"),
                         ({"clutch_rate_limit": (0.0, 1e5)}, "clutch_rate_limit"),
                         ({"obs_noise": (-1, 0)}, "obs_noise"),
                         ({"grade": (-0.1, 0.6)}, "grade")):
        with pytest.raises(ValueError, match=name):
            Randomization(**kwargs)
    off = Randomization(mass=None, mu_kinetic=None, grade=None, mu_static_ratio=None)
    env = DDCTShiftEnv(randomize=off)
    env.reset(seed=0)
    assert env.core.scenarios[0].params == P  # every factor off: the nominal car
    assert Randomization(mass=[0.9, 1.1]).mass == (0.9, 1.1)


def test_set_distribution_switches_to_the_wide_randomization():
    venv = DDCTShiftVectorEnv(2, randomize=True)
    venv.set_distribution(randomize="wide")
    assert venv.core.distribution.randomization == WIDE
    venv.reset(seed=0)
    assert all(venv.core.scenarios[i].actuators for i in range(2))


# --------------------------------------------------------------------------------------------- suites
def test_robust_wide_suite_layout_draws_and_seeds():
    robust, wide = suites.load("robust"), suites.load("robust_wide")
    assert len(wide) == len(robust) == 40 * suites.ROBUST_DRAWS
    assert [(s["shift"], s["pedal"]) for s in wide] == [(s["shift"], s["pedal"]) for s in robust]
    assert not {s["seed"] for s in wide} & {s["seed"] for s in robust}
    assert all(s["seed"] >= suites.EVAL_SEED_BASE for s in wide)
    for s in wide:
        p = s["params"]
        assert set(s) == {"shift", "pedal", "grade", "params", "actuators", "obs_noise", "seed"}
        assert set(p) == {"vehicle_mass", "mu_kinetic", "mu_static", "friction_radius_cl1", "friction_radius_cl2",
                          "engine_torque_factor"}
        assert WIDE.mass[0] <= p["vehicle_mass"] / P.vehicle_mass <= WIDE.mass[1]
        assert 1.0 <= p["mu_static"] / p["mu_kinetic"] <= WIDE.mu_static_ratio[1] + 1e-5
        assert WIDE.engine_torque[0] <= p["engine_torque_factor"] <= WIDE.engine_torque[1]
        assert WIDE.clutch_rate_limit[0] <= s["actuators"]["clutch_rate_limit"] <= WIDE.clutch_rate_limit[1]
        assert WIDE.obs_noise[0] <= s["obs_noise"] <= WIDE.obs_noise[1]
    assert suites.generate("robust_wide") == wide
    # the robust suite is still the default randomization, around the nominal car
    assert suites.randomized(31_415_926, 3) == robust


def test_held_out_suites_of_either_distribution(tmp_path, monkeypatch):
    written = {}
    for distribution in ("robust", "robust_wide"):
        path = tmp_path / f"{distribution}.json"
        argv = ["suites", "--holdout", str(path), "--distribution", distribution, "--draws", "2"]
        monkeypatch.setattr("sys.argv", argv)
        suites.main()
        written[distribution] = json.loads(path.read_text())
    assert len(written["robust"]) == len(written["robust_wide"]) == 80
    assert "actuators" in written["robust_wide"][0] and "actuators" not in written["robust"][0]
    shipped = {s["seed"] for name in suites.SUITES for s in suites.load(name)}
    for scen in written.values():
        assert not {s["seed"] for s in scen} & shipped
    assert not {s["seed"] for s in written["robust"]} & {s["seed"] for s in written["robust_wide"]}
    monkeypatch.setattr("sys.argv", ["suites", "--holdout", str(tmp_path / "x.json"), "--distribution", "wide"])
    with pytest.raises(SystemExit):
        suites.main()
    # a corner of a distribution: one shift at one pedal, many draws, the same seeds' range
    corner = tmp_path / "corner.json"
    monkeypatch.setattr("sys.argv", ["suites", "--holdout", str(corner), "--distribution", "robust_wide", "--shifts",
                                     "2-1", "--pedals", "0", "--draws", "7"])
    suites.main()
    scen = json.loads(corner.read_text())
    assert len(scen) == 7 and {(s["shift"], s["pedal"]) for s in scen} == {("2-1", 0.0)}
    assert len({s["params"]["vehicle_mass"] for s in scen}) == 7 and not {s["seed"] for s in scen} & shipped
    for bad in (["--shifts", "2-4"], ["--pedals", "1.5"], ["--pedals", "x"], ["--draws", "0"]):
        monkeypatch.setattr("sys.argv", ["suites", "--holdout", str(tmp_path / "y.json"), *bad])
        with pytest.raises(SystemExit):
            suites.main()
        assert not (tmp_path / "y.json").exists()


def test_robust_wide_rolls_out_with_the_paper_controller():
    """The suite runs end to end through reset options; the paper controller (tuned on the
    nominal car, 120/120 on robust) completes most of it."""
    from baselines.paper_controller import PaperController
    from ddct_gym.rollout import rollout

    result = rollout(PaperController(), suites.load("robust_wide"))
    assert np.isfinite(result.metrics["peak_jerk"]).all() and np.isfinite(result.metrics["friction_work"]).all()
    assert result.metrics["success"].mean() > 0.8

