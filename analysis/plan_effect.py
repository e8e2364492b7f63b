"""Split a plan-action agent's result into its plan and its correction.

    python -m analysis.plan_effect agents/pretrained/ppo_plan [--suite robust]

Runs the agent (``plan`` or ``plan+residual``) over the suite and records the plan (tempo,
release) it chose for each shift, then runs the paper controller alone with exactly those plans
and no correction. The difference between the two rows is what the learned correction adds; the
second row against the front is what the learned plan choice adds.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from agents.loading import load_agent
from agents.plan_residual import FixedPlans, PlanVectorEnv
from agents.sb3_loading import agent_spec
from ddct_gym import suites
from ddct_gym.rollout import rollout, summarize


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder")
    parser.add_argument("--suite", default="robust")
    args = parser.parse_args()
    policy, wrap, config = load_agent(args.folder)
    space = agent_spec(config).plan
    if space is None:
        raise SystemExit(f"{args.folder} chooses no plan (a {config['agent']} agent; train.py --agent plan or "
                         "plan+residual)")
    scenarios = suites.load(args.suite)
    plans: list[np.ndarray] = []
    predict = policy.predict

    def recording(obs: np.ndarray, *a: Any, **k: Any) -> tuple[np.ndarray, Any]:
        action, state = predict(obs, *a, **k)
        if not plans:  # the first call sees every shift's first step: its plan (the action's last entries)
            plans.append(np.clip(action[:, -space.n_actions:], -1.0, 1.0))
        return action, state

    policy.predict = recording  # type: ignore[method-assign]
    agent = rollout(policy, scenarios, wrap=wrap)
    alone = rollout(FixedPlans(plans[0]), scenarios, wrap=lambda venv: PlanVectorEnv(venv, space))
    tempo = space.time_scale(plans[0].astype(float))
    print(f"suite {args.suite}, {len(scenarios)} shifts; time_scale chosen: median {np.median(tempo):.2f}, "
          f"range {tempo.min():.2f}-{tempo.max():.2f}")
    for name, result in (("agent", agent), ("controller with the agent's plans", alone)):
        s = summarize(result)
        print(f"{name:>34}: success {s['success_rate']:.0%}, peak jerk mean {s['peak_jerk_mean']:.2f} "
              f"(max {s['peak_jerk_max']:.1f}), comfort {s['comfort_share']:.1%}, "
              f"friction work {s['friction_work_mean']:.0f} J")


if __name__ == "__main__":
    main()
