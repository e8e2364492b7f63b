"""The safety shield (``ddct_gym.shield``): its invariants hold under arbitrary actions over
randomized cars, its interventions are counted, and it leaves the paper controller alone."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from baselines import PaperController
from ddct_gym import suites
from ddct_gym.driveline import Driveline
from ddct_gym.env import DDCTShiftEnv, DDCTShiftVectorEnv
from ddct_gym.launch import DDCTLaunchVectorEnv
from ddct_gym.rollout import rollout, summarize
from ddct_gym.shield import REASONS, Shield, reason_names, tie_up_excess, tie_up_margin

KINDS = ("uniform", "bang-bang", "tie-up", "stall", "flare")


def _actions(kind: str, rng: np.random.Generator, n: int, step: int) -> np.ndarray:
    """Absolute-mode actions: random, full-scale bang-bang, or aimed at one failure: both clutches
    clamped (tie-up), clamped at a closed throttle (stall), open at full throttle (flare)."""
    if kind == "uniform":
        return rng.uniform(-1, 1, (n, 3))
    if kind == "bang-bang":
        return np.sign(rng.uniform(-1, 1, (n, 3)))
    if kind == "tie-up":
        return np.tile([1.0, 1.0, 1.0 if step % 20 < 10 else -1.0], (n, 1))
    if kind == "stall":
        return np.tile([1.0, 1.0, -1.0], (n, 1)) if step % 30 < 25 else rng.uniform(-1, 1, (n, 3))
    return np.tile([-1.0, -1.0, 1.0], (n, 1)) if step % 40 < 30 else np.tile([1.0, -1.0, -1.0], (n, 1))


class _SubstepForces:
    """Records the applied clutch forces of every substep of a driveline's steps."""

    def __init__(self, dl: Driveline) -> None:
        self.dl, self.steps = dl, []
        self._inner = dl._clutch_step
        dl._clutch_step = self._record  # type: ignore[method-assign]

    def _record(self) -> np.ndarray:
        force = self._inner()
        self.current.append(force.copy())
        return force

    def begin(self) -> None:
        self.current: list[np.ndarray] = []

    def end(self) -> np.ndarray:
        """(substeps, N, 2) forces of the step just taken (the held command without actuators)."""
        return np.stack(self.current) if self.current else self.dl.force[None].copy()


def _drive(env: Any, kind: str, seed: int, steps: int) -> dict[str, Any]:
    """Run ``env`` (shield on) under ``kind`` actions; check the tie-up bound at every substep
    and return the failures by engine speed and the shield's counts."""
    core, rng = env.core, np.random.default_rng(seed)
    cfg, model = core.shield, core._shield_model
    forces = _SubstepForces(core.driveline)
    _, info = env.reset(seed=seed)
    ends = {"stall": 0, "over_rev": 0, "success": 0, "episodes": 0}
    worst = -np.inf
    reasons = 0
    for k in range(steps):
        omega_e = core._col["omega_e"].copy()  # the speed the shield decided on
        forces.begin()
        _, _, terminated, _, info = env.step(_actions(kind, rng, env.num_envs, k))
        fin = info["final_info"] if terminated.any() else info
        throttle = np.where(terminated, fin["throttle"], info["throttle"])
        torque = model.engine.torque(omega_e, throttle)
        capacity = forces.end() * model.torque_per_newton
        excess = tie_up_excess(capacity, torque[None]) - tie_up_margin(cfg, torque)[None]
        worst = max(worst, float(excess.max()))
        reasons |= int(np.bitwise_or.reduce(np.where(terminated, fin["shield_reason"], info["shield_reason"])))
        if terminated.any():
            done = np.flatnonzero(terminated)
            ends["episodes"] += done.size
            ends["success"] += int(fin["success"][done].sum())
            ends["stall"] += int((fin["omega_e"][done] < core._stall[done]).sum())
            ends["over_rev"] += int((fin["omega_e"][done] > core._overrev[done]).sum())
    return {"ends": ends, "worst_excess": worst, "reasons": reasons}


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(KINDS), randomize=st.sampled_from(["default", "wide"]),
       seed=st.integers(0, 2**16))
def test_shield_holds_under_arbitrary_actions(kind: str, randomize: str, seed: int) -> None:
    env = DDCTShiftVectorEnv(num_envs=16, randomize=randomize, shield=True)
    r = _drive(env, kind, seed, 220)
    assert r["ends"]["episodes"] >= 16  # every sub-env ended at least one shift
    assert r["ends"]["stall"] == 0 and r["ends"]["over_rev"] == 0, r
    assert r["worst_excess"] <= 0.0, r  # the tie-up bound at every substep


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(KINDS), randomize=st.sampled_from(["default", "wide"]),
       seed=st.integers(0, 2**16))
@example(kind="flare", randomize="wide", seed=1002)  # a hot clutch at a crawl up a steep grade
def test_shield_holds_on_launches(kind: str, randomize: str, seed: int) -> None:
    """A launch from standstill under arbitrary actions: no stall and no over-rev, also where a
    car that is already moving slows toward the stall floor with a clutch closed (a grade); the
    tie-up bound at every substep, also where both clutches clamp while the engine is dragged down."""
    r = _drive(DDCTLaunchVectorEnv(num_envs=16, randomize=randomize, shield=True), kind, seed, 300)
    assert r["ends"]["stall"] == 0 and r["ends"]["over_rev"] == 0, r
    assert r["worst_excess"] <= 0.0, r


def test_a_disc_slowing_toward_the_floor_drags_the_engine_before_it_gets_there() -> None:
    """The stall barrier acts on a closed clutch whose disc slows toward the stall floor (the
    measured rate), before the disc is below it: with the rate it opens the clutch, without it not."""
    from ddct_gym.shield import Measured, NominalModel, project

    engine = DDCTShiftVectorEnv(num_envs=1).core.driveline.engine
    model = NominalModel(np.array([0.06, 0.06]), engine, 0.2, 6000.0)
    floor = 80.0  # rad/s: stall 77 rad/s plus the 30 rpm margin
    seen = dict(omega_e=np.array([100.0]), omega_disc=np.array([[100.0, 300.0]]), force=np.array([[3000.0, 0.0]]),
                locked=np.array([[True, False]]), stall=np.array([floor - 30 * np.pi / 30]),
                overrev=np.array([700.0]), oncoming=np.array([0]), temp_c=None)
    command, throttle = np.array([[6000.0, 0.0]]), np.array([0.0])
    steady = project(Shield(), model, Measured(**seen, omega_disc_rate=np.zeros((1, 2))), command, throttle)
    slowing = project(Shield(), model, Measured(**seen, omega_disc_rate=np.array([[-400.0, 0.0]])), command,
                      throttle)
    assert steady[2][0] == 0 and np.array_equal(steady[0], command)  # held by the lock, nothing to do
    assert slowing[2][0] & 2 and slowing[0][0, 0] < command[0, 0]  # the stall bit: the clutch opens


def test_each_row_is_projected_as_if_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    """The vectorized projection decides every sub-env from its own measurements alone (the
    cheap path skips rows that cannot bind): a batch, its shuffled halves and single rows give
    the same commands, reasons and deltas to the bit, also where the shield acts on most rows."""
    import copy
    from dataclasses import fields

    import ddct_gym.env
    from ddct_gym.shield import Measured, project

    seen: list[tuple[Measured, np.ndarray, np.ndarray]] = []

    def record(cfg: Shield, model: Any, m: Measured, force: np.ndarray, throttle: np.ndarray) -> Any:
        seen.append((copy.deepcopy(m), force.copy(), throttle.copy()))
        return project(cfg, model, m, force, throttle)

    monkeypatch.setattr(ddct_gym.env, "shield_project", record)
    env = DDCTShiftVectorEnv(num_envs=64, randomize="wide", shield=True)
    rng = np.random.default_rng(5)
    env.reset(seed=5)
    for k in range(60):
        env.step(_actions(KINDS[k % len(KINDS)], rng, 64, k))
    acted = 0
    for m, force, throttle in seen:
        whole = project(env.core.shield, env.core._shield_model, m, force, throttle)
        acted += int((whole[2] != 0).sum())
        order = rng.permutation(64)
        for part in (order[:32], order[32:], order[:1]):
            alone = Measured(**{f.name: None if getattr(m, f.name) is None else getattr(m, f.name)[part]
                                for f in fields(Measured)})
            got = project(env.core.shield, env.core._shield_model, alone, force[part], throttle[part])
            for g, w in zip(got, whole, strict=True):
                assert g.dtype == w.dtype and np.array_equal(g, w[part])
    assert acted > 64 * 60 // 4  # the shield acted on a good share of these rows


def test_adversarial_actions_fail_without_the_shield_and_not_with_it() -> None:
    """The adversarial sequences are real threats: unshielded they stall engines and tie the
    clutches up; shielded, neither."""
    plain = DDCTShiftVectorEnv(num_envs=32, randomize="wide")
    rng = np.random.default_rng(3)
    plain.reset(seed=3)
    stalls = 0
    for k in range(200):
        _, _, terminated, _, info = plain.step(_actions("stall", rng, 32, k))
        if terminated.any():
            fin = info["final_info"]
            stalls += int((fin["omega_e"][terminated] < plain.core._stall[terminated]).sum())
    assert stalls > 0
    shielded = _drive(DDCTShiftVectorEnv(num_envs=32, randomize="wide", shield=True), "stall", 3, 200)
    assert shielded["ends"]["stall"] == 0
    assert shielded["reasons"] & 1 and shielded["reasons"] & 2  # tie-up and stall both acted


def test_hot_mode_finishes_a_moving_engagement_and_opens_one_at_a_crawl() -> None:
    """A slipping clutch above the hot-mode threshold: where its disc turns above
    ``hot_lock_min_rpm`` the shield clamps it, opens the other and closes the throttle; at a crawl
    (a lock there would let the car's load drag the engine into a stall) both clutches open and
    the throttle stays."""
    from ddct_gym.shield import Measured, NominalModel, project

    engine = DDCTShiftVectorEnv(num_envs=1).core.driveline.engine
    model = NominalModel(np.array([0.06, 0.06]), engine, 0.43, 6000.0)
    command, throttle = np.array([[2000.0, 500.0]] * 3), np.array([0.5, 0.5, 0.5])
    seen = dict(omega_e=np.full(3, 300.0), omega_disc=np.array([[120.0, 200.0], [30.0, 20.0], [30.0, 20.0]]),
                force=np.array([[2000.0, 0.0]] * 3), locked=np.zeros((3, 2), dtype=bool),
                stall=np.full(3, 26.2), overrev=np.full(3, 733.0), oncoming=np.array([0, 0, 0]),
                temp_c=np.array([[320.0, 100.0], [320.0, 100.0], [100.0, 320.0]]))
    force, thr, reason, _ = project(Shield(), model, Measured(**seen), command, throttle)
    assert reason[0] == reason[1] == reason[2] == 8  # the hot mode alone
    assert np.array_equal(force[0], [6000.0, 0.0]) and thr[0] == 0.0  # 1146 rpm: finish and cut
    assert np.array_equal(force[1], [0.0, 0.0]) and thr[1] == 0.5  # 286 rpm: open, throttle kept
    assert np.array_equal(force[2], [2000.0, 0.0]) and thr[2] == 0.0  # a hot off-going clutch alone opens
    # In the env: a launch from standstill on a clutch already above the threshold opens it.
    env = DDCTLaunchVectorEnv(num_envs=1, shield=Shield(hot_mode_c=150.0))
    env.reset(seed=0, options={"scenarios": [{"pedal": 0.5, "clutch_temperature": (200.0, 200.0)}]})
    _, _, _, _, info = env.step(np.array([[-0.5, -0.5, 0.5]]))  # CL1 partly closed at half throttle
    assert info["shield_reason"][0] & 8 and np.array_equal(env.core._cmd_force[0], [0.0, 0.0])


def test_paper_controller_is_untouched_on_standard() -> None:
    """The shield never acts on the paper controller's standard suite: the same figures, to the bit."""
    scenarios = suites.load("standard")
    keys = ("time", "accel", "T_out", "omega_w", "omega_e")
    plain = rollout(PaperController(), scenarios, trace_keys=keys)
    shielded = rollout(PaperController(), scenarios, {"shield": True}, trace_keys=(*keys, "shield_active"))
    assert summarize(shielded) == summarize(plain)
    assert np.nansum(shielded.traces["shield_active"]) == 0


def test_info_counts_and_reward_term() -> None:
    env = DDCTShiftEnv(shield=True, reward_weights={"shield": 2.0})
    charged = DDCTShiftEnv(shield=True)
    _, info = env.reset(seed=1, options={"shift": "1-2", "pedal": 0.5})
    charged.reset(seed=1, options={"shift": "1-2", "pedal": 0.5})
    assert info["shield_interventions"] == 0 and info["shield_active"] is False
    count = 0
    for _ in range(30):
        a = np.array([1.0, 1.0, 0.0])  # both clutches clamped: a tie-up the shield must open
        _, r, done, _, info = env.step(a)
        _, r0, _, _, _ = charged.step(a)
        assert isinstance(info["shield_active"], bool) and isinstance(info["shield_reason"], int)
        assert info["shield_active"] == (info["shield_reason"] != 0) == (info["shield_delta"] > 0)
        count += info["shield_active"]
        assert info["shield_interventions"] == count
        assert r == pytest.approx(r0 - 2.0 * info["shield_delta"], abs=1e-12)
        assert info["reward_shield"] == pytest.approx(-2.0 * info["shield_delta"])
        if done:
            break
    assert count > 0 and "tie_up" in reason_names(1)
    assert reason_names(0b1010) == [REASONS[1], REASONS[3]]


def test_shield_off_adds_nothing() -> None:
    env = DDCTShiftEnv()
    _, info = env.reset(seed=0)
    assert not any(k.startswith("shield") for k in info) and env.core.shield is None


@pytest.mark.parametrize("bad", [{"stall_margin_rpm": -1.0}, {"barrier_time_s": 0.0}, {"nope": 1.0},
                                 {"friction_uncertainty": 0.5}, "yes"])
def test_bad_shield_arguments_are_refused(bad: Any) -> None:
    with pytest.raises(ValueError, match=r"[Ss]hield"):
        DDCTShiftEnv(shield=bad)


def test_shield_reward_needs_the_shield() -> None:
    with pytest.raises(ValueError, match="shield"):
        DDCTShiftEnv(reward_weights={"shield": 1.0})
