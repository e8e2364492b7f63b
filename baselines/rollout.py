"""Run a policy over a list of scenarios as one batch and return per-scenario metrics.

A thin front end to ``ddct_gym.rollout`` (one definition of the metrics, that of
docs/environment.md, shared with ``evaluate.py``): sub-env i runs ``scenarios[i]`` once,
seeded ``seed + i`` unless the scenario carries its own ``seed``; the run stops when every
shift has ended.

    from baselines import PaperController
    from baselines.rollout import rollout
    out = rollout(PaperController(), [dict(shift="1-2", pedal=0.3, speed_kmh=17.51)], traces=1)
    out["peak_jerk"][0], out["traces"][0]["jerk"]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ddct_gym.rollout import rollout as _rollout

METRICS = ("success", "peak_jerk", "rms_jerk", "friction_work", "friction_work_norm", "shift_duration",
           "torque_hole", "vdv", "comfort")


def rollout(policy: Any, scenarios: Sequence[dict[str, Any]], seed: int = 0, env_kwargs: dict[str, Any] | None = None,
            traces: int = 0) -> dict[str, Any]:
    """Metrics of ``policy`` on every scenario (arrays of length n) plus optional traces.

    Returns a dict with the arrays of ``METRICS`` (``friction_work_norm`` is the normalized
    friction work ``W / (0.5 (I_e + I_in) delta_omega^2)``), ``failure`` (list of "" / "stall" /
    "overrev" / "timeout"), ``scenarios`` and, when ``traces > 0``, ``traces``: a list of
    per-step trace dicts (time, omega_e, omega_cl1, omega_cl2, F1, F2, T_out, jerk, throttle,
    v, ...) of the first ``traces`` scenarios, cut at the step each shift ended.
    """
    scen = [dict(s) for s in scenarios]
    for i, s in enumerate(scen):
        s.setdefault("seed", int(seed) + i)
    res = _rollout(policy, scen, env_kwargs=env_kwargs)
    out: dict[str, Any] = {k: np.asarray(res.metrics[k]) for k in METRICS if k in res.metrics}
    out["failure"] = list(res.failure)
    out["scenarios"] = res.scenarios
    if traces:
        rows = []
        for i in range(min(int(traces), len(scen))):
            valid = ~np.isnan(res.traces["time"][i])
            rows.append({k: v[i][valid] for k, v in res.traces.items()})
        out["traces"] = rows
    return out


def controller_front(scenarios: Sequence[dict[str, Any]], env_kwargs: dict[str, Any] | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The paper controller's front on ``scenarios``: mean peak jerk (m/s^3) and mean friction
    work (J) at each setting of ``FRONT_TIME_SCALES``, the curve learned agents are judged against
    (``ddct_gym.metrics.front_work`` interpolates it)."""
    from baselines.paper_controller import FRONT_TIME_SCALES, PaperController

    # The controller acts in the env's absolute mode, whatever mode an agent trains in.
    env_kwargs = {**(env_kwargs or {}), "action_mode": "absolute"}
    runs = [_rollout(PaperController(time_scale=x), scenarios, env_kwargs).metrics for x in FRONT_TIME_SCALES]
    return np.array([m["peak_jerk"].mean() for m in runs]), np.array([m["friction_work"].mean() for m in runs])
