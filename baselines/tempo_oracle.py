"""How much a per-shift choice of the controller's time_scale could gain, by hindsight.

    python -m baselines.tempo_oracle [--suite robust] [--weights 100,200,400] [--releases 0,0.05,0.1,0.15]

Runs the paper controller over the suite at a grid of ``time_scale`` settings, then, for
each jerk weight lam (J per m/s^3), picks per shift the setting with the least
``friction work + lam * peak jerk`` among those within 10 m/s^3 (the least jerky one where
none is). Two pickers: ``oracle`` sees each shift's true parameters (an upper bound no
policy reaches), ``by scenario`` one setting per (shift, pedal) group, which is what an
observing policy could learn. Prints each allocation against the single-setting front,
the comparison ``evaluate.py --front`` makes for a learned agent. ``--releases`` adds the
off-going clutch's release time (``t_release``, s) as a second choice: the grid is then every
(time_scale, release) pair, the front still the single-``time_scale`` one at the default
release.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from baselines import FRONT_TIME_SCALES, PaperController, controller_front
from ddct_gym import suites
from ddct_gym.metrics import front_work
from ddct_gym.rollout import rollout

SCALES = FRONT_TIME_SCALES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", default="robust")
    parser.add_argument("--weights", default="50,100,200,400")
    parser.add_argument("--releases", default="", help="comma-separated t_release grid (s) as a second choice")
    args = parser.parse_args()
    scenarios = suites.load(args.suite)
    releases = [float(r) for r in args.releases.split(",")] if args.releases else [None]
    runs = [rollout(PaperController(time_scale=x) if r is None else PaperController(time_scale=x, t_release=r),
                    scenarios).metrics for r in releases for x in SCALES]
    jerk = np.array([m["peak_jerk"] for m in runs])
    work = np.array([m["friction_work"] for m in runs])
    if releases == [None]:  # the grid is the front's own settings
        front_jerk, front_mean = jerk.mean(axis=1), work.mean(axis=1)
    else:
        front_jerk, front_mean = controller_front(scenarios)
    groups = defaultdict(list)
    for i, s in enumerate(scenarios):
        groups[(s["shift"], s.get("pedal"))].append(i)
    print(f"suite {args.suite}: {len(scenarios)} shifts, time_scale grid {SCALES}"
          + (f", release grid {releases} s" if releases != [None] else ""))
    print("front:", ", ".join(f"{x:g}: {j:.2f} m/s^3 {w:.0f} J" for x, j, w in zip(SCALES, front_jerk, front_mean,
                                                                                     strict=True)))
    print(f"{'lam':>5} {'picker':>12} {'jerk':>6} {'work J':>7} {'front J':>8} {'below':>7} {'comfort':>8}")
    for lam in (float(x) for x in args.weights.split(",")):
        for name, pick in zip(("oracle", "by scenario"), allocations(jerk, work, list(groups.values()), lam),
                              strict=True):
            j, w = jerk[pick, np.arange(len(scenarios))], work[pick, np.arange(len(scenarios))]
            at = front_work(j.mean(), front_jerk, front_mean)
            print(f"{lam:>5.0f} {name:>12} {j.mean():>6.2f} {w.mean():>7.0f} {at:>8.0f} {1 - w.mean() / at:>7.1%} "
                  f"{np.mean(j <= 10.0):>8.1%}")


def allocations(jerk: np.ndarray, work: np.ndarray, groups: list[list[int]], lam: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Setting index per shift (arrays are settings x shifts): the per-shift oracle, and one
    setting per group; both minimise work + lam * jerk, a shift above 10 m/s^3 counting 1e9."""
    cost = work + lam * jerk + 1e9 * (jerk > 10.0)
    by_group = np.zeros(cost.shape[1], dtype=int)
    for idx in groups:
        by_group[idx] = cost[:, idx].sum(axis=1).argmin()
    return cost.argmin(axis=0), by_group


if __name__ == "__main__":
    main()
