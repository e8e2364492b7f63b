"""The shifts that stay above the comfort bound for every policy tried, and why.

    python -m analysis.hard_shifts robust_wide agents/pretrained/ppo_scratch agents/pretrained/ppo_plan

Runs the paper controller at every ``time_scale`` of its front and each given policy (an agent
folder, or any ``evaluate.py`` policy spec) over the suite, and lists the shifts whose lowest
peak |jerk| over all of them stays above ``COMFORT_JERK`` (10 m/s^3), with the factors drawn for
each. Only runs that complete the shift count, as in the comfort share: a run that fails has no
peak here (infinite). ``--static-as-kinetic`` reruns the controller's sweep on those shifts with
``mu_static`` set to ``mu_kinetic``: if their peaks then fall below the bound, the
static-to-kinetic breakaway is what keeps them above it.
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines import FRONT_TIME_SCALES
from ddct_gym import suites
from ddct_gym.metrics import COMFORT_JERK
from ddct_gym.params import DDCTParams
from ddct_gym.rollout import rollout


def lowest_peaks(specs: Sequence[str], scenarios: list[dict[str, Any]]) -> np.ndarray:
    """Each shift's lowest peak |jerk| (m/s^3) over the policy specs (``agents.policies.make_policy``'s)
    that complete it (infinite where none does)."""
    from agents.policies import make_policy

    peaks = []
    for spec in specs:
        policy, wrap, env_kwargs = make_policy(spec)
        m = rollout(policy, scenarios, env_kwargs, wrap=wrap).metrics
        peaks.append(np.where(m["success"], np.asarray(m["peak_jerk"], float), np.inf))
    return np.min(np.array(peaks), axis=0)


def sweep_specs() -> list[str]:
    return [f"paper:time_scale={x:g}" for x in FRONT_TIME_SCALES]


def hard_shifts(scenarios: list[dict[str, Any]], policies: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the shifts above the bound for the whole sweep and every policy, their lowest peak)."""
    lowest = lowest_peaks([*sweep_specs(), *policies], scenarios)
    hard = np.flatnonzero(lowest > COMFORT_JERK)
    return hard, lowest[hard]


def static_as_kinetic(scenarios: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The scenarios with ``mu_static`` set to ``mu_kinetic`` (of their own draw, else the defaults)."""
    out = copy.deepcopy(scenarios)
    for s in out:
        params = s.setdefault("params", {})
        params["mu_static"] = params.get("mu_kinetic", DDCTParams().mu_kinetic)
    return out


def describe(scenario: dict[str, Any]) -> str:
    p = scenario.get("params", {})
    ratio = p["mu_static"] / p["mu_kinetic"] if "mu_static" in p and "mu_kinetic" in p else float("nan")
    return (f"{scenario['shift']} at pedal {scenario['pedal']:g}, mu_static/mu_kinetic {ratio:.3f}, "
            f"mu_kinetic {p.get('mu_kinetic', float('nan')):.3f}, mass {p.get('vehicle_mass', float('nan')):.0f} kg, "
            f"grade {scenario.get('grade', 0.0):+.3f}")


def _lowest(peak: float) -> str:
    return f"lowest peak {peak:.2f} m/s^3" if np.isfinite(peak) else "no run completes it"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("suite", help="a suite name or JSON file (suites.load)")
    parser.add_argument("policy", nargs="*", help="agent folders or evaluate.py policy specs beside the sweep")
    parser.add_argument("--static-as-kinetic", action="store_true",
                        help="rerun the controller's sweep on the hard shifts with mu_static = mu_kinetic")
    args = parser.parse_args(argv)
    scenarios = suites.load(args.suite)
    hard, lowest = hard_shifts(scenarios, args.policy)
    print(f"{args.suite}: {hard.size} of {len(scenarios)} shifts above {COMFORT_JERK:g} m/s^3 for the controller's "
          f"{len(FRONT_TIME_SCALES)} time_scale settings and {len(args.policy)} other policies")
    for i, low in zip(hard.tolist(), lowest.tolist(), strict=True):
        print(f"  #{i}: {describe(scenarios[i])}; {_lowest(low)}")
    if args.static_as_kinetic and hard.size:
        flat = static_as_kinetic([scenarios[i] for i in hard])
        best = lowest_peaks(sweep_specs(), flat)
        print("with mu_static = mu_kinetic, the controller's sweep: "
              + ", ".join(f"#{i} {_lowest(b)}" for i, b in zip(hard.tolist(), best.tolist(), strict=True)))


if __name__ == "__main__":
    main()
