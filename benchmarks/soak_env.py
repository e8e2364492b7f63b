"""Soak test of DDCTShift-v0: many random-action env-steps, checking every number the env hands out.

The native vector env runs with the wide domain randomization (``Randomization.wide()``:
mass, kinetic friction, static-to-kinetic friction ratio, both friction radii, engine torque
error, grade, clutch actuator lag and rate limit, sensor noise, every factor drawn per
episode) over all ten shifts and a mix of random policies (uniform, bang-bang, held constant,
and a random "shift-like" one that opens the off-going clutch and keeps the throttle at the
pedal, so that shifts also succeed). Every step checks: observations float32, finite and
inside the observation space; rewards and every numeric info value finite; reward components
summing to the reward; the jerk term capped; ``final_obs`` / ``final_info`` of ended sub-envs
finite and in bounds; the new episode's first observation at time 0; and for every ended
episode its ending (success, stall, over-rev, time limit) with the failure penalty above the
cumulative step cost of each success. Non-finite numbers and exceptions raised by the env are
counted (an exception resets the env and the run goes on); the run fails if either count is
not zero.

    python benchmarks/soak_env.py [--num-envs 1024] [--steps 1000] [--seed 0] [--delta] [--noise 0.01]
                                  [--randomize wide|default]

(the default is 1024 x 1000 ~ 1e6 env-steps; ``tests/test_env.py`` runs a 1e5-step version).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from ddct_gym import observation as ob
from ddct_gym.env import CONTROL_DT, DELTA_THROTTLE, EPISODE_LIMIT, action_from_commands
from ddct_gym.scenarios import WIDE, Randomization
from ddct_gym.shield import REASONS

MODES = ("uniform", "bang-bang", "held", "shift-like")


def old_clutch(shift_names: np.ndarray) -> np.ndarray:
    """1 or 2: the clutch of the old gear of each shift name (odd gears on CL1)."""
    return np.array([1 if int(str(s).split("-")[0]) % 2 else 2 for s in shift_names], dtype=np.int64)


class MixedPolicy:
    """Random actions (N, 3), each sub-env following one of ``MODES`` per episode (absolute mode).

    In delta mode (``delta=True``) the shift-like mode ramps the off-going force down at full
    rate, the oncoming one up at random rates and moves the throttle to the pedal.
    """

    def __init__(self, num_envs: int, rng: np.random.Generator, force_max: float, delta: bool = False) -> None:
        self.n, self.rng, self.force_max, self.delta = num_envs, rng, force_max, delta
        self.mode = np.zeros(num_envs, dtype=np.int64)
        self.held = np.zeros((num_envs, 3), dtype=np.float32)
        self.restart(np.arange(num_envs))

    def restart(self, idx: np.ndarray) -> None:
        """New episodes in sub-envs ``idx``: draw their modes and held actions."""
        self.mode[idx] = self.rng.integers(0, len(MODES), idx.size)
        self.held[idx] = self.rng.uniform(-1, 1, (idx.size, 3))

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        n, rng = self.n, self.rng
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        a = np.where((self.mode == 1)[:, None], np.sign(a), a)
        a = np.where((self.mode == 2)[:, None], self.held, a)
        shiftlike = self.mode == 3
        if shiftlike.any():
            rows, new = np.arange(n), 2 - old_clutch(info["shift"])  # column of the oncoming clutch
            pedal = obs[:, ob.INDEX["pedal"]].astype(float)
            if self.delta:  # off-going force down, oncoming up at random rates, throttle to the pedal
                shift = np.zeros((n, 3), dtype=np.float32)
                shift[rows, 1 - new] = -1.0
                shift[rows, new] = rng.uniform(0, 1, n)
                shift[:, 2] = np.clip((pedal - obs[:, ob.INDEX["throttle"]]) / DELTA_THROTTLE, -1, 1)
            else:
                force = np.zeros((n, 2))
                force[rows, new] = rng.uniform(0, 1, n) * self.force_max
                shift = action_from_commands(force, pedal, self.force_max)
            a[shiftlike] = shift[shiftlike]
        return a


def _count_nonfinite_info(info: dict[str, Any], rows: np.ndarray | slice, where: str, log: list[str]) -> int:
    """Non-finite numbers among the numeric info values of ``rows`` (each key logged once per call)."""
    count = 0
    for key, value in info.items():
        if key.startswith("_") or key in ("shift", "final_obs", "final_info"):
            continue
        v = np.asarray(value)[rows]
        if v.dtype.kind in "fiub":
            bad = ~np.isfinite(v.astype(float))
            if bad.any():
                count += int(bad.sum())
                log.append(f"{where}: info[{key!r}] not finite: {v[bad][:5]}")
    return count


def _check_obs(obs: np.ndarray, where: str, log: list[str]) -> int:
    """Checks dtype and bounds (of the finite entries); returns the number of non-finite entries."""
    if obs.dtype != np.float32:
        raise AssertionError(f"{where}: observation dtype {obs.dtype}, expected float32")
    finite = np.isfinite(obs)
    if not finite.all():
        log.append(f"{where}: {int((~finite).sum())} non-finite observation entries")
    low_ok, high_ok = (obs >= ob.LOW) | ~finite, (obs <= ob.HIGH) | ~finite
    if not (low_ok.all() and high_ok.all()):
        bad = np.argwhere(~(low_ok & high_ok))[0]
        raise AssertionError(f"{where}: observation {ob.NAMES[bad[-1]]} = {obs[tuple(bad)]} outside the bounds")
    return int((~finite).sum())


def soak(num_envs: int = 256, steps: int = 400, seed: int = 0, action_mode: str = "absolute",
         obs_noise: float = 0.0, verbose: bool = False, randomize: Randomization | bool | str = WIDE,
         strict: bool = True, shield: bool = False) -> dict[str, Any]:
    """Run and check with the randomization ``randomize`` (the wide one by default). Raises
    ``AssertionError`` at the first violated check, and (``strict``) at the end if any number
    was not finite or the env raised. Returns counts and extremes, among them ``nonfinite``
    (non-finite numbers seen) and ``exceptions`` (exceptions the env raised); with ``shield``
    (the safety shield on) also ``shield_steps``, the steps it changed the commands, by reason."""
    # the unshaped reward: its parts sum to the reward, and its step costs have a known bound
    env = gym.make_vec("DDCTShift-v0", num_envs=num_envs, randomize=randomize, action_mode=action_mode,
                       obs_noise=obs_noise, reward_weights={}, shield=shield)
    core = env.unwrapped.core
    w = core.reward_weights
    rpm = 2 * np.pi / 60  # the nominal limits (randomization leaves them alone)
    stall, overrev = core.params.engine_stall_rpm * rpm, core.params.engine_overrev_rpm * rpm
    rng = np.random.default_rng(seed + 12345)
    policy = MixedPolicy(num_envs, rng, core.force_max, delta=action_mode == "delta")
    obs, info = env.reset(seed=seed)
    log: list[str] = []  # the non-finite numbers and exceptions seen
    nonfinite = _check_obs(obs, "reset", log) + _count_nonfinite_info(info, slice(None), "reset", log)
    exceptions = 0
    factors = FactorRanges()
    factors.add(core, np.arange(num_envs))
    cum_step_cost = np.zeros(num_envs)
    ends = dict.fromkeys(("success", "stall", "overrev", "time_limit"), 0)
    by_mode = np.zeros((len(MODES), 2), dtype=np.int64)  # (episodes, successes) per mode
    extremes = {"max_abs_jerk": 0.0, "max_friction_work": 0.0, "max_success_step_cost": 0.0,
                "jerk_cap_hits": 0, "shifts_seen": set()}
    jerk_floor = -w.jerk * w.jerk_cap
    shield_steps = dict.fromkeys(("any", *REASONS), 0)
    start = time.perf_counter()
    for k in range(steps):
        where = f"step {k}"
        action = policy(obs, info)
        try:
            obs, reward, terminated, truncated, info = env.step(action)
        except Exception as e:  # counted; the run goes on from a fresh reset
            exceptions += 1
            log.append(f"{where}: {type(e).__name__}: {e}")
            obs, info = env.reset(seed=seed + 1_000_003 * exceptions)
            policy.restart(np.arange(num_envs))
            cum_step_cost[:] = 0.0
            continue
        if reward.shape != (num_envs,):
            raise AssertionError(f"{where}: reward shape {reward.shape}")
        if terminated.dtype != bool or truncated.dtype != bool or truncated.any():
            raise AssertionError(f"{where}: terminated/truncated must be bool arrays; no truncation without a limit")
        ended = terminated | truncated
        if shield:
            reason = np.where(ended, info["final_info"]["shield_reason"], info["shield_reason"]) if ended.any() \
                else info["shield_reason"]
            shield_steps["any"] += int(np.count_nonzero(reason))
            for bit, name in enumerate(REASONS):
                shield_steps[name] += int(np.count_nonzero(reason >> bit & 1))
        bad = _check_obs(obs, where, log) + _count_nonfinite_info(info, slice(None), where, log)
        bad += int((~np.isfinite(reward)).sum())
        if ended.any():
            idx = np.flatnonzero(ended)
            bad += _check_obs(np.stack([info["final_obs"][i] for i in idx]), f"{where} final_obs", log)
            bad += _count_nonfinite_info(info["final_info"], idx, f"{where} final_info", log)
        if bad:  # counted; the step's other checks need finite numbers
            nonfinite += bad
            log.append(f"{where}: {bad} non-finite numbers (reward, observation or info)")
            policy.restart(np.flatnonzero(ended))
            cum_step_cost[ended] = 0.0
            continue
        # the step's figures: final_info for ended sub-envs, top-level info for the others
        step_info = info
        if ended.any():
            fin = info["final_info"]
            if not (np.array_equal(info["_final_obs"], ended) and np.array_equal(info["_final_info"], ended)):
                raise AssertionError(f"{where}: _final_obs/_final_info masks differ from the ended envs")
            idx = np.flatnonzero(ended)
            if not np.all(obs[idx, ob.INDEX["time"]] == 0.0):
                raise AssertionError(f"{where}: an autoreset observation is not at time 0")
            step_info = {key: np.where(ended, fin[key], info[key])
                         for key in ("jerk", "reward_jerk", "reward_work", "reward_time", "reward_comfort",
                                     "reward_terminal")}
        parts = np.stack([step_info[key] for key in ("reward_jerk", "reward_work", "reward_time", "reward_comfort",
                                                     "reward_terminal")])
        if not np.allclose(parts.sum(axis=0), reward, rtol=1e-12, atol=1e-12):
            raise AssertionError(f"{where}: reward components do not sum to the reward")
        if (step_info["reward_jerk"] < jerk_floor - 1e-12).any():
            raise AssertionError(f"{where}: jerk reward below its cap {jerk_floor}")
        extremes["jerk_cap_hits"] += int((step_info["reward_jerk"] <= jerk_floor + 1e-12).sum())
        extremes["max_abs_jerk"] = max(extremes["max_abs_jerk"], float(np.abs(step_info["jerk"]).max()))
        cum_step_cost -= reward - step_info["reward_terminal"]
        if ended.any():
            fin = info["final_info"]
            for i in np.flatnonzero(ended).tolist():
                term_r = fin["reward_terminal"][i]
                duration = fin["shift_duration"][i]
                by_mode[policy.mode[i], 0] += 1
                extremes["shifts_seen"].add(str(fin["shift"][i]))
                extremes["max_friction_work"] = max(extremes["max_friction_work"], float(fin["friction_work"][i]))
                if fin["success"][i]:
                    ends["success"] += 1
                    by_mode[policy.mode[i], 1] += 1
                    if not (term_r == w.success_bonus and 0.0 < duration <= EPISODE_LIMIT):
                        raise AssertionError(f"{where}: success of env {i} with terminal reward {term_r}, "
                                             f"duration {duration}")
                    if not cum_step_cost[i] < w.failure_penalty:
                        raise AssertionError(f"{where}: a success cost {cum_step_cost[i]} >= failure penalty")
                    extremes["max_success_step_cost"] = max(extremes["max_success_step_cost"], cum_step_cost[i])
                else:
                    if not (term_r == -w.failure_penalty and duration == EPISODE_LIMIT):
                        raise AssertionError(f"{where}: failure of env {i} with terminal reward {term_r}, "
                                             f"duration {duration}")
                    omega_e, t = fin["omega_e"][i], fin["time"][i]
                    if omega_e < stall:
                        ends["stall"] += 1
                    elif omega_e > overrev:
                        ends["overrev"] += 1
                    elif abs(t - EPISODE_LIMIT) < 0.5 * CONTROL_DT:
                        ends["time_limit"] += 1
                    else:
                        raise AssertionError(f"{where}: env {i} failed at t={t} without stall or over-rev")
            idx = np.flatnonzero(ended)
            cum_step_cost[idx] = 0.0
            policy.restart(idx)
            factors.add(core, idx)
        if verbose and (k + 1) % max(1, steps // 10) == 0:
            print(f"  {k + 1}/{steps} steps, {time.perf_counter() - start:.1f} s, ends {ends}")
    elapsed = time.perf_counter() - start
    env.close()
    if strict and (nonfinite or exceptions):
        raise AssertionError(f"{nonfinite} non-finite numbers, {exceptions} exceptions; first: {log[:5]}")
    return {"env_steps": num_envs * steps, "seconds": elapsed, "ends": ends, "nonfinite": nonfinite,
            "exceptions": exceptions, "log": log,
            **({"shield_steps": shield_steps} if shield else {}), "factor_ranges": factors.ranges(),
            "episodes_by_mode": {m: (int(e), int(s)) for m, (e, s) in zip(MODES, by_mode, strict=True)}, **extremes}


class FactorRanges:
    """The lowest and highest value of each randomized quantity over the episodes started."""

    NAMES = ("vehicle_mass", "mu_kinetic", "mu_static_ratio", "friction_radius_cl1", "friction_radius_cl2",
             "engine_torque_factor", "grade", "clutch_time_constant", "clutch_rate_limit", "obs_noise")

    def __init__(self) -> None:
        self.low = dict.fromkeys(self.NAMES, np.inf)
        self.high = dict.fromkeys(self.NAMES, -np.inf)

    def add(self, core: Any, rows: np.ndarray) -> None:
        for i in rows.tolist():
            s = core.scenarios[i]
            p = s.params
            values = (p.vehicle_mass, p.mu_kinetic, p.mu_static / p.mu_kinetic, p.friction_radius_cl1,
                      p.friction_radius_cl2, p.engine_torque_factor, s.grade,
                      s.actuators.get("clutch_time_constant", 0.0), s.actuators.get("clutch_rate_limit", np.inf),
                      core.obs_noise if s.obs_noise is None else s.obs_noise)
            for name, v in zip(self.NAMES, values, strict=True):
                self.low[name], self.high[name] = min(self.low[name], v), max(self.high[name], v)

    def ranges(self) -> dict[str, tuple[float, float]]:
        return {name: (float(self.low[name]), float(self.high[name])) for name in self.NAMES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--delta", action="store_true", help="action_mode='delta'")
    parser.add_argument("--noise", type=float, default=0.0, help="obs_noise (the wide randomization draws its own)")
    parser.add_argument("--randomize", choices=("wide", "default"), default="wide",
                        help="Randomization.wide() (every factor, the default) or Randomization()")
    parser.add_argument("--shield", action="store_true", help="the safety shield on; counts its interventions")
    args = parser.parse_args()
    mode = "delta" if args.delta else "absolute"
    print(f"DDCTShift-v0 soak: {args.num_envs} envs x {args.steps} steps = {args.num_envs * args.steps:,} env-steps, "
          f"randomize={args.randomize!r}, all ten shifts, action_mode={mode}, obs_noise={args.noise}, seed={args.seed}"
          f"{', shield on' if args.shield else ''}")
    r = soak(args.num_envs, args.steps, args.seed, mode, args.noise, verbose=True, randomize=args.randomize,
             strict=False, shield=args.shield)
    print(f"non-finite numbers: {r['nonfinite']}, exceptions: {r['exceptions']}")
    for line in r["log"][:20]:
        print(f"  {line}")
    if r["nonfinite"] or r["exceptions"]:
        raise SystemExit("FAILED")
    print(f"OK in {r['seconds']:.1f} s ({r['env_steps'] / r['seconds']:,.0f} env-steps/s). Checked every step:")
    print("  observations float32, finite, inside the observation space (also final_obs); new episodes at time 0")
    print("  rewards and all numeric info values finite (also final_info); components sum to the reward;")
    print("  jerk term >= -w_jerk * jerk_cap; terminal reward = bonus on success, -penalty on failure;")
    print("  every failure is a stall, an over-rev or the 2.0 s limit; shift_duration in (0, 2] on success, 2.0 else;")
    print("  each success's cumulative step cost below the failure penalty")
    print(f"episode ends: {r['ends']}")
    if args.shield:
        steps = r["shield_steps"]
        print(f"shield interventions (steps): {steps['any']:,} of {r['env_steps']:,} "
              f"({steps['any'] / r['env_steps']:.2%}); by reason " + ", ".join(f"{k} {steps[k]:,}" for k in REASONS))
    print(f"episodes (ended, successes) by policy mode: {r['episodes_by_mode']}")
    print(f"shifts seen at episode ends: {sorted(r['shifts_seen'])}")
    print("randomized quantities over the episodes started (min .. max):")
    for name, (lo, hi) in r["factor_ranges"].items():
        print(f"  {name}: {lo:.6g} .. {hi:.6g}")
    print(f"max |jerk| {r['max_abs_jerk']:.1f} m/s^3, jerk-cap hits {r['jerk_cap_hits']}, "
          f"max friction work {r['max_friction_work'] / 1e3:.1f} kJ, "
          f"max step cost of a success {r['max_success_step_cost']:.2f}")


if __name__ == "__main__":
    main()
