"""The controller's front shift by shift: what an agent saves against the controller's own
``time_scale`` sweep on the same shift, at the agent's peak jerk on that shift.

The suite-level comparison (``ddct_gym.metrics.front_work`` at a policy's mean peak jerk) is
steep near the front's knee, so a policy gains most of its margin there by lowering a few
outliers. Per shift, each shift's own sweep is the yardstick: ``saving_i = 1 - W_i /
front_i(J_i)``, with ``front_i`` the sweep's (peak jerk, friction work) points of shift i,
linear between them and its nearest end beyond them.
"""

from __future__ import annotations

import numpy as np

from ddct_gym.metrics import front_work


def per_shift_front(jerk: np.ndarray, sweep_jerk: np.ndarray, sweep_work: np.ndarray) -> np.ndarray:
    """Each shift's own front (J) at the policy's peak jerk on it: ``jerk`` (n,), the sweep's
    peak jerks and friction works (settings, n)."""
    jerk, sweep_jerk, sweep_work = np.asarray(jerk, float), np.asarray(sweep_jerk, float), np.asarray(sweep_work, float)
    if sweep_jerk.shape != sweep_work.shape or sweep_jerk.shape[1:] != jerk.shape:
        raise ValueError(f"the sweep must be (settings, {jerk.shape[0]}) for peak jerk and friction work alike")
    return np.array([front_work(jerk[i], sweep_jerk[:, i], sweep_work[:, i]) for i in range(jerk.size)])


def per_shift_savings(jerk: np.ndarray, work: np.ndarray, sweep_jerk: np.ndarray, sweep_work: np.ndarray
                      ) -> np.ndarray:
    """``1 - W_i / front_i(J_i)`` for every shift: positive where the policy needs less friction
    work than the controller's own front on that shift at the same peak jerk."""
    return 1.0 - np.asarray(work, float) / per_shift_front(jerk, sweep_jerk, sweep_work)


def summary(savings: np.ndarray) -> dict[str, float]:
    """Mean and median per-shift saving, and the share of shifts at or below their own front."""
    savings = np.asarray(savings, float)
    return {"per_shift_saving_mean": float(np.mean(savings)), "per_shift_saving_median": float(np.median(savings)),
            "at_or_below_own_front": float(np.mean(savings >= 0.0))}
