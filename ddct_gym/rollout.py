"""Run a policy over a list of scenarios as one batch, and measure every shift.

Any policy with SB3's ``predict(obs, state=None, episode_start=None, deterministic=True)``
works: the paper controller, the open-loop ramp, a loaded SB3 model. Sub-environment i runs
scenario i (reset options plus its ``seed``) once; the run stops when every shift has ended.
The metrics are those of ``ddct_gym.metrics`` (defined in docs/environment.md).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ddct_gym import metrics
from ddct_gym.env import CONTROL_DT, DDCTShiftVectorEnv
from ddct_gym.sharded import ShardedShiftVectorEnv

TRACE_KEYS = ("time", "omega_e", "omega_in", "omega_cl1", "omega_cl2", "omega_out", "omega_w", "v", "accel", "jerk",
              "T_e", "T_in", "T_cl1", "T_cl2", "T_out", "F1", "F2", "throttle", "lock", "friction_work")
METRIC_KEYS = ("success", "peak_jerk", "rms_jerk", "comfort", "friction_work", "friction_work_norm",
               "shift_duration", "torque_hole", "vdv")
# Shifts by what they ask of the controller: with the pedal (nearly) released the engine only has
# to be brought to the new gear's speed; with it down, a torque must be handed over as well, in an
# upshift before the engine is slowed and in a downshift after it is sped up.
SHIFT_GROUPS = ("power-off", "power-on upshift", "power-on downshift")
POWER_OFF_PEDAL = 0.1  # pedal (0..1) below which a shift counts as power-off
# Power-on shifts split further by pedal: a deeper pedal hands over more torque and brings a
# harder breakaway. (band name, lowest pedal of the band); a band runs to the next one's start.
PEDAL_BANDS = (("pedal < 0.4", POWER_OFF_PEDAL), ("pedal 0.4-0.7", 0.4), ("pedal > 0.7", 0.7))
BANDED_GROUPS = tuple(f"{kind}, {band}" for kind in SHIFT_GROUPS[1:] for band, _ in PEDAL_BANDS)


def shift_group(pedal: float, upshift: bool) -> str:
    """A shift's entry of ``SHIFT_GROUPS``: power-off below ``POWER_OFF_PEDAL``, else by direction."""
    return SHIFT_GROUPS[0] if pedal < POWER_OFF_PEDAL else SHIFT_GROUPS[1] if upshift else SHIFT_GROUPS[2]


def banded_group(pedal: float, upshift: bool) -> str:
    """A power-on shift's entry of ``BANDED_GROUPS`` (its kind and pedal band); power-off as is."""
    kind = shift_group(pedal, upshift)
    if kind == SHIFT_GROUPS[0]:
        return kind
    band = [name for name, low in PEDAL_BANDS if pedal >= low][-1]
    return f"{kind}, {band}"


class Policy(Protocol):
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


@dataclass
class RolloutResult:
    """Per-scenario metrics (arrays of length n) and per-step traces (n, steps), NaN after the end."""

    scenarios: list[dict[str, Any]]
    metrics: dict[str, np.ndarray]
    traces: dict[str, np.ndarray]
    failure: list[str] = field(default_factory=list)
    groups: list[str] = field(default_factory=list)  # each shift's entry of SHIFT_GROUPS
    bands: list[str] = field(default_factory=list)  # each shift's banded_group
    final_nodes: np.ndarray | None = None  # (n, 6): the thermal node temperatures each episode left (launches)

    def trace(self, i: int) -> dict[str, np.ndarray]:
        """Scenario ``i``'s per-step traces (``TRACE_KEYS``) up to the step its shift ended."""
        valid = ~np.isnan(self.traces["time"][i])
        return {k: v[i][valid] for k, v in self.traces.items()}


def rollout(policy: Policy, scenarios: Sequence[dict[str, Any]], env_kwargs: dict[str, Any] | None = None,
            wrap: Callable[[Any], Any] | None = None, deterministic: bool = True, max_steps: int = 400,
            env_class: type = DDCTShiftVectorEnv, measure: Callable[..., RolloutResult] | None = None,
            trace_keys: tuple[str, ...] = TRACE_KEYS, workers: int = 1) -> RolloutResult:
    """Run ``policy`` once on every scenario (one sub-env each) and measure the shifts.

    ``wrap`` may wrap the vector env (e.g. a residual agent's observation augmentation)
    before the policy sees it; the measurements always come from the base env's info.
    ``env_class``, ``measure`` (``_measure``'s arguments) and ``trace_keys`` serve other tasks
    on the same core (``ddct_gym.launch_rollout``). ``workers`` > 1 steps the batch in that
    many processes (``ddct_gym.sharded``; at most one per scenario), to the same results.
    """
    scenarios = [dict(s) for s in scenarios]
    n = len(scenarios)
    if workers == 1:
        return _rollout(policy, scenarios, env_class(num_envs=n, **(env_kwargs or {})), wrap, deterministic,
                        max_steps, measure, trace_keys)
    if measure is not None:
        raise ValueError("workers > 1 measures with the shift rollout's own measure only")
    base = ShardedShiftVectorEnv(n, min(workers, n), env_class=env_class, **(env_kwargs or {}))
    try:
        return _rollout(policy, scenarios, base, wrap, deterministic, max_steps, measure, trace_keys)
    finally:
        base.close()


def _rollout(policy: Policy, scenarios: list[dict[str, Any]], base: Any, wrap: Callable[[Any], Any] | None,
             deterministic: bool, max_steps: int, measure: Callable[..., RolloutResult] | None,
             trace_keys: tuple[str, ...]) -> RolloutResult:
    n = len(scenarios)
    env = wrap(base) if wrap is not None else base
    seeds = [int(s.get("seed", i)) for i, s in enumerate(scenarios)]
    options = [{k: v for k, v in s.items() if k != "seed"} for s in scenarios]
    obs, info = env.reset(seed=seeds, options={"scenarios": options})
    traces = {k: np.full((n, max_steps + 1), np.nan) for k in trace_keys}
    _record(traces, info, 0, np.ones(n, dtype=bool), trace_keys)
    running = np.ones(n, dtype=bool)
    length = np.zeros(n, dtype=int)
    state, episode_start = None, np.ones(n, dtype=bool)
    final: dict[str, np.ndarray] = {}
    for step in range(1, max_steps + 1):
        action, state = policy.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        obs, _, terminated, truncated, info = env.step(action)
        ended = terminated | truncated
        episode_start = ended
        source = info
        if ended.any():
            final_info = info["final_info"]
            source = {k: np.where(ended, final_info[k], info[k]) if k in final_info else info[k] for k in trace_keys}
            newly = ended & running
            for k in ("success", "peak_jerk", "friction_work", "shift_duration", "omega_e"):
                final.setdefault(k, np.full(n, np.nan))
                final[k][newly] = final_info[k][newly]
        _record(traces, source, step, running, trace_keys)
        length[running] = step
        running &= ~ended
        if not running.any():
            break
    if running.any():
        raise RuntimeError(f"{running.sum()} shifts did not end within {max_steps} steps")
    return (measure or _measure)(base, scenarios, traces, final, length)


def _core_arrays(env: Any, *paths: str) -> list[Any]:
    """Attributes of the env's core by dotted path, of every sub-env (a sharded env's joined)."""
    if isinstance(env, ShardedShiftVectorEnv):
        return env.gather_core(*paths)
    return [operator.attrgetter(path)(env.core) for path in paths]


def _record(traces: dict[str, np.ndarray], info: dict[str, Any], step: int, mask: np.ndarray,
            keys: tuple[str, ...]) -> None:
    for k in keys:
        traces[k][mask, step] = np.asarray(info[k], dtype=float)[mask]


def _measure(env: DDCTShiftVectorEnv | ShardedShiftVectorEnv, scenarios: list[dict[str, Any]],
             traces: dict[str, np.ndarray], final: dict[str, np.ndarray], length: np.ndarray) -> RolloutResult:
    n = len(scenarios)
    steps = traces["time"].shape[1]
    valid = np.arange(steps)[None, :] <= length[:, None]
    accel = np.where(valid, traces["accel"], np.nan)
    t_out = np.where(valid, traces["T_out"], np.nan)
    hole = metrics.torque_hole(t_out, t_out[:, 0], t_out[np.arange(n), length])
    vdv = metrics.vibration_dose_value(accel, accel[:, 0], CONTROL_DT)
    # Autoreset restarted every sub-env with its own scenario, so the gear pair is the same.
    ratios, old_clutch, pedal, engine = _core_arrays(env, "driveline.ratios", "old_clutch", "pedal",
                                                     "driveline.engine")
    old_is_cl1 = old_clutch == 1
    ratio_old = np.where(old_is_cl1, ratios[:, 0], ratios[:, 1])
    ratio_new = np.where(old_is_cl1, ratios[:, 1], ratios[:, 0])
    omega_w0 = traces["omega_w"][:, 0]
    delta = metrics.shift_speed_change(ratio_old, ratio_new, omega_w0)
    p = env.params
    work = final["friction_work"]
    success = final["success"].astype(bool)
    duration = np.where(success, final["shift_duration"], 2.0)
    peak = final["peak_jerk"]
    omega_e = final["omega_e"]
    failure = np.select([success, omega_e < engine.stall_speed, omega_e > engine.overrev_speed],
                        ["", "stall", "overrev"], "timeout").tolist()
    m = {
        "success": success,
        "peak_jerk": peak,
        "rms_jerk": metrics.rms_jerk(accel, CONTROL_DT),
        "comfort": metrics.comfortable(peak, success),
        "friction_work": work,
        "friction_work_norm": metrics.normalized_friction_work(work, p.inertia_engine, p.inertia_input, delta),
        "shift_duration": duration,
        "torque_hole": hole,
        "vdv": vdv,
    }
    kinds = list(zip(pedal.tolist(), (ratio_new < ratio_old).tolist(), strict=True))
    return RolloutResult(scenarios, m, {k: np.where(valid, v, np.nan) for k, v in traces.items()}, failure,
                         [shift_group(*k) for k in kinds], [banded_group(*k) for k in kinds])


def selected(result: RolloutResult, select: np.ndarray | None) -> dict[str, np.ndarray]:
    """The result's metrics, of the episodes a boolean ``select`` picks (None: all)."""
    return result.metrics if select is None else {k: np.asarray(v)[select] for k, v in result.metrics.items()}


def common_summary(m: dict[str, np.ndarray]) -> dict[str, float]:
    """The figures shifts and launches share: count, success rate, peak jerk (mean, max), RMS
    jerk, comfort share and friction work (means)."""
    return {
        "n": float(len(m["success"])),
        "success_rate": float(np.mean(m["success"])),
        "peak_jerk_mean": float(np.mean(m["peak_jerk"])),
        "peak_jerk_max": float(np.max(m["peak_jerk"])),
        "rms_jerk_mean": float(np.mean(m["rms_jerk"])),
        "comfort_share": float(np.mean(m["comfort"])),
        "friction_work_mean": float(np.mean(m["friction_work"])),
    }


def summarize(result: RolloutResult, select: np.ndarray | None = None) -> dict[str, float]:
    """Suite-level figures (means and maxima over the suite, or over the shifts a boolean ``select``
    picks); a failed shift counts 2.0 s, never NaN."""
    m = selected(result, select)
    return {**common_summary(m), **{f"{k}_mean": float(np.mean(m[k]))
                                    for k in ("friction_work_norm", "shift_duration", "torque_hole", "vdv")}}


def summarize_groups(result: RolloutResult) -> dict[str, dict[str, float]]:
    """``summarize`` over each entry of ``SHIFT_GROUPS`` that has shifts, in that order, then
    over each entry of ``BANDED_GROUPS`` that has shifts."""
    out = {}
    for labels, names in ((result.groups, SHIFT_GROUPS), (result.bands, BANDED_GROUPS)):
        groups = np.array(labels)
        out.update({g: summarize(result, groups == g) for g in names if (groups == g).any()})
    return out
