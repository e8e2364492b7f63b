"""Run a policy over launch scenarios and measure every launch; abuse chains run in turn.

A launch scenario may carry ``after_previous_s``: it starts from the thermal node
temperatures the suite's previous scenario left, cooled for that many seconds without friction
heat (``ddct_gym.thermal.cooled``), the repeated launches of an abuse test. Scenarios without
it run together as one batch on the native vector env (``ddct_gym.rollout.rollout``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ddct_gym import metrics
from ddct_gym.env import CONTROL_DT
from ddct_gym.launch import LAUNCH_LIMIT, DDCTLaunchVectorEnv
from ddct_gym.rollout import TRACE_KEYS, Policy, RolloutResult, common_summary, rollout, selected
from ddct_gym.thermal import PLATE, ThermalParams, cooled

CHAIN_KEY = "after_previous_s"
LAUNCH_TRACE_KEYS = (*TRACE_KEYS, "temp_cl1", "temp_cl2", "mu_cl1", "heat_stored", "heat_lost")
LAUNCH_METRIC_KEYS = ("success", "peak_jerk", "rms_jerk", "comfort", "friction_work", "launch_duration",
                      "start_temp", "peak_temp", "temp_rise", "end_bulk_temp", "min_mu")
LAUNCH_STEPS = round(LAUNCH_LIMIT / CONTROL_DT)
GRADE_GROUPS = (("flat", 0.0), ("grade up to 8 %", 0.01), ("grade 8-15 %", 0.08), ("grade above 15 %", 0.15))


def grade_group(grade: float) -> str:
    """A launch's group by the tangent of its grade (rad)."""
    return [name for name, low in GRADE_GROUPS if np.tan(grade) >= low - 1e-9][-1]


def _measure(env: DDCTLaunchVectorEnv, scenarios: list[dict[str, Any]], traces: dict[str, np.ndarray],
             final: dict[str, np.ndarray], length: np.ndarray) -> RolloutResult:
    n = len(scenarios)
    valid = np.arange(traces["time"].shape[1])[None, :] <= length[:, None]
    accel = np.where(valid, traces["accel"], np.nan)
    success = final["success"].astype(bool)
    peak = final["peak_jerk"]
    temps = np.where(valid, np.fmax(traces["temp_cl1"], traces["temp_cl2"]), np.nan)
    start = temps[:, 0]
    failure = ["" if success[i] else "stall" if final["omega_e"][i] < env.core.driveline.engine.stall_speed
               else "overrev" if final["omega_e"][i] > env.core.driveline.engine.overrev_speed else "timeout"
               for i in range(n)]
    nodes = env.final_nodes.copy()
    m = {
        "success": success,
        "peak_jerk": peak,
        "rms_jerk": metrics.rms_jerk(accel, CONTROL_DT),
        "comfort": metrics.comfortable(peak, success),
        "friction_work": final["friction_work"],
        "launch_duration": np.where(success, final["shift_duration"], LAUNCH_LIMIT),
        "start_temp": start,
        "peak_temp": np.nanmax(temps, axis=1),
        "temp_rise": np.nanmax(temps, axis=1) - start,
        "end_bulk_temp": nodes[:, PLATE[0]],
        "min_mu": np.nanmin(np.where(valid, traces["mu_cl1"], np.nan), axis=1),
    }
    groups = [grade_group(s.get("grade", 0.0)) for s in scenarios]
    return RolloutResult(scenarios, m, {k: np.where(valid, v, np.nan) for k, v in traces.items()}, failure,
                         groups, groups, final_nodes=nodes)


def launch_rollout(policy: Policy, scenarios: Sequence[dict[str, Any]], env_kwargs: dict[str, Any] | None = None
                   ) -> RolloutResult:
    """Run ``policy`` once on every launch scenario and measure the launches; a scenario with
    ``after_previous_s`` runs after the one before it, from the temperatures that one left."""
    scenarios = [dict(s) for s in scenarios]
    kwargs = dict(env_kwargs or {})
    if not any(CHAIN_KEY in s for s in scenarios):
        return _batch(policy, scenarios, kwargs)
    thermal = kwargs.get("thermal", True)
    params = thermal if isinstance(thermal, ThermalParams) else ThermalParams(**thermal) \
        if isinstance(thermal, dict) else ThermalParams()
    parts, nodes = [], None
    for s in scenarios:
        run = {k: v for k, v in s.items() if k != CHAIN_KEY}
        if CHAIN_KEY in s and nodes is not None:
            run["thermal_nodes"] = [round(float(t), 9) for t in cooled(params, nodes, float(s[CHAIN_KEY]))[0]]
        part = _batch(policy, [run], kwargs)
        nodes = part.final_nodes
        parts.append(part)
    return _joined(parts, scenarios)


def _batch(policy: Policy, scenarios: list[dict[str, Any]], env_kwargs: dict[str, Any]) -> RolloutResult:
    return rollout(policy, scenarios, env_kwargs, max_steps=LAUNCH_STEPS, env_class=DDCTLaunchVectorEnv,
                   measure=_measure, trace_keys=LAUNCH_TRACE_KEYS)


def _joined(parts: list[RolloutResult], scenarios: list[dict[str, Any]]) -> RolloutResult:
    """One result of the launches of ``parts``, in order."""
    def cat(values: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(values)

    return RolloutResult(scenarios, {k: cat([p.metrics[k] for p in parts]) for k in parts[0].metrics},
                         {k: cat([p.traces[k] for p in parts]) for k in parts[0].traces},
                         [x for p in parts for x in p.failure], [x for p in parts for x in p.groups],
                         [x for p in parts for x in p.bands], cat([p.final_nodes for p in parts]))


def summarize_launches(result: RolloutResult, select: np.ndarray | None = None) -> dict[str, float]:
    """Suite-level figures of launches (means and maxima; a failed launch counts ``LAUNCH_LIMIT``)."""
    m = selected(result, select)
    return {
        **common_summary(m),
        "launch_duration_mean": float(np.mean(m["launch_duration"])),
        "temp_rise_mean": float(np.mean(m["temp_rise"])),
        "peak_temp_max": float(np.max(m["peak_temp"])),
        "end_bulk_temp_max": float(np.max(m["end_bulk_temp"])),
        "min_mu": float(np.min(m["min_mu"])),
    }


