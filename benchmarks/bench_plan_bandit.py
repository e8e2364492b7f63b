"""Speed of the plan bandit (``agents.plan``): shifts per second of plan-agent training's env.

Builds the env as ``train.py --agent plan`` does with ``agents/hyperparams/ppo_plan.yml`` (its
randomization, reward weights and plan space), feeds uniformly random plans (a fresh
agent's exploration) and prints, per size N:

- shifts/s of ``PlanBanditVectorEnv`` (its step and reset, no policy), and per second of this
  process's CPU time (steadier than the wall clock when other jobs share the machine);
- the 10 ms steps a bandit step ran against its shifts' mean length, and the share of the
  batch's row-steps that went to the wanted shifts (the rest is the wait for the slowest), and
  how many discarded shifts ended (and cost an autoreset) per wanted one;
- a straggler-free reference: the same env layers stepped on with the paper controller and
  autoreset (every sub-env always on a shift; each at a random plan), in shifts/s. A bandit
  step cannot start a shift before the policy chose its plan, so this bounds what keeping the
  batch full could reach.

- the bandit's all-reset step (every sub-env starts its next shift from its seed, one
  vectorized reset of the native env), in us per sub-env, with the part spent computing the
  step matrices of the new cars and the part drawing the scenarios.

``--compare MODULE`` measures another module's ``PlanBanditVectorEnv`` in alternation with the
first, under the same load (an A/B comparison; e.g. an older copy of agents/plan.py on
``PYTHONPATH``).

    python benchmarks/bench_plan_bandit.py [--sizes 64 256] [--steps 4] [--rounds 2]
                                           [--module agents.plan] [--compare MODULE]
                                           [--reset-sizes 512]
"""

from __future__ import annotations

import argparse
import importlib
import time
from typing import Any

import gymnasium as gym
import numpy as np

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.plan_residual import FixedPlans, PlanSpace, PlanVectorEnv
from ddct_gym.env import RewardWeights

# agents/hyperparams/ppo_plan.yml
WEIGHTS = RewardWeights(time=0.002, friction_work=1.0, jerk=0.05, comfort=2.0, failure_penalty=2000.0,
                        peak_jerk=0.3, comfort_peak=5.0, comfort_peak_cap=100.0)
SPACE = PlanSpace((0.3, 2.0), release_max=0.15)


def shaped_env(n: int) -> gym.vector.VectorEnv:
    return gym.make_vec("DDCTShift-v0", num_envs=n, randomize=True, reward_weights=WEIGHTS)


class StepCounter(gym.vector.VectorWrapper):
    """Counts the 10 ms steps the bandit runs, and the row-steps of the shifts it reset (the
    wanted ones; a row's later shifts until the next reset are discarded ones)."""

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        super().__init__(env)
        self.steps = 0
        self.wanted_row_steps = 0
        self.discarded_ends = 0  # discarded shifts that ended (each an autoreset more)
        self._wanted = np.zeros(env.num_envs, dtype=bool)

    def reset(self, **kwargs: Any) -> Any:
        self._wanted[:] = True
        return self.env.reset(**kwargs)

    def step(self, actions: Any) -> Any:
        self.steps += 1
        self.wanted_row_steps += int(self._wanted.sum())
        result = self.env.step(actions)
        ended = result[2] | result[3]
        self.discarded_ends += int((ended & ~self._wanted).sum())
        self._wanted &= ~ended
        return result


def bench_bandit(module: str, n: int, steps: int, seed: int) -> dict[str, float]:
    bandit_class = importlib.import_module(module).PlanBanditVectorEnv
    counter = StepCounter(shaped_env(n))
    bandit = bandit_class(counter, SPACE)
    rng = np.random.default_rng(seed)
    bandit.reset(seed=seed)
    bandit.step(rng.uniform(-1, 1, (n, SPACE.n_actions)).astype(np.float32))  # warm-up
    counter.steps = counter.wanted_row_steps = counter.discarded_ends = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        bandit.step(rng.uniform(-1, 1, (n, SPACE.n_actions)).astype(np.float32))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    mean_length = counter.wanted_row_steps / (n * steps)
    batch_steps = counter.steps / steps
    return {"shifts_per_s": n * steps / wall, "shifts_per_cpu_s": n * steps / cpu, "batch_steps": batch_steps,
            "mean_length": mean_length, "useful": mean_length / batch_steps,
            "discarded_ends": counter.discarded_ends / (n * steps)}


def bench_reference(n: int, env_steps: int, seed: int) -> tuple[float, float]:
    """Shifts/s of the controller on the plan layer with autoreset: a batch that is always full."""
    env = PlanVectorEnv(shaped_env(n), SPACE)
    plans = FixedPlans(np.random.default_rng(seed).uniform(-1, 1, (n, SPACE.n_actions)))
    obs, _ = env.reset(seed=seed)
    for _ in range(50):  # warm-up, and shifts out of step with each other
        obs, *_ = env.step(plans.predict(obs)[0])
    ended = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(env_steps):
        obs, _, terminated, truncated, _ = env.step(plans.predict(obs)[0])
        ended += int((terminated | truncated).sum())
    return ended / (time.perf_counter() - t0), ended / (time.process_time() - c0)


def bench_all_reset(n: int, rounds: int, seed: int) -> tuple[float, float, float]:
    """us per sub-env of the bandit's all-reset step (the fastest of ``rounds``), and of its
    step-matrix computation and its scenario draws (in that same round)."""
    from agents.plan import PlanBanditVectorEnv
    from ddct_gym.scenarios import ScenarioDistribution

    bandit = PlanBanditVectorEnv(shaped_env(n), SPACE)
    bandit.reset(seed=seed)
    driveline = bandit.env.unwrapped.core.driveline
    parts = {"matrices": 0.0, "draws": 0.0}

    def timed(method: Any, part: str) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                parts[part] += time.perf_counter() - t0

        return run

    driveline._table_add = timed(driveline._table_add, "matrices")
    draw = ScenarioDistribution.draw
    ScenarioDistribution.draw = timed(draw, "draws")
    rng = np.random.default_rng(seed)
    best = (np.inf, 0.0, 0.0)
    try:
        for _ in range(rounds):
            seeds = rng.integers(2**63, size=n)
            parts.update(matrices=0.0, draws=0.0)
            t0 = time.perf_counter()
            bandit._start(seeds)
            wall = time.perf_counter() - t0
            if wall < best[0]:
                best = (wall, parts["matrices"], parts["draws"])
    finally:
        ScenarioDistribution.draw = draw
    return tuple(1e6 * x / n for x in best)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[64, 256])
    parser.add_argument("--steps", type=int, default=4, help="bandit steps measured per size and round")
    parser.add_argument("--rounds", type=int, default=2, help="rounds, each measuring every module and the reference")
    parser.add_argument("--module", default="agents.plan")
    parser.add_argument("--compare", default=None, help="another module with a PlanBanditVectorEnv, measured in turn")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reset-sizes", type=int, nargs="*", default=[512],
                        help="sizes of the all-reset measurement (none: skip it)")
    args = parser.parse_args()
    modules = [args.module, *([args.compare] if args.compare else [])]
    for n in args.sizes:
        for r in range(args.rounds):
            for module in modules:
                b = bench_bandit(module, n, args.steps, args.seed + r)
                print(f"N={n:5d} round {r} {module:24s} {b['shifts_per_s']:5.0f} shifts/s "
                      f"({b['shifts_per_cpu_s']:4.0f} per CPU s)  "
                      f"{b['batch_steps']:5.0f} steps per bandit step, shifts {b['mean_length']:4.0f} on average "
                      f"({100 * b['useful']:.0f} % of the batch's row-steps); "
                      f"{b['discarded_ends']:.2f} discarded shifts ended per shift", flush=True)
            ref, ref_cpu = bench_reference(n, 300, args.seed + r)
            print(f"N={n:5d} round {r} {'straggler-free reference':24s} {ref:5.0f} shifts/s "
                  f"({ref_cpu:4.0f} per CPU s)", flush=True)
    for n in args.reset_sizes:
        total, matrices, draws = bench_all_reset(n, max(args.rounds, 3), args.seed)
        print(f"N={n:5d} all-reset step: {total:5.0f} us per sub-env ({matrices:.0f} step matrices of the new cars, "
              f"{draws:.0f} scenario draws)", flush=True)


if __name__ == "__main__":
    main()
