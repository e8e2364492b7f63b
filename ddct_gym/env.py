"""DDCTShift-v0: one gear shift of a dry dual-clutch transmission as a Gymnasium task.

## Description

A passenger car with a dry dual-clutch transmission (the driveline of "Gearshift control
for dry dual-clutch transmissions": engine, torsional input shaft, two dry clutches with
stick-slip, gearbox, output shaft, wheel and vehicle) drives in the old gear with its clutch
locked; the next gear is preselected on the other shaft. At t = 0 the shift is commanded.
The agent moves both clutch normal forces and the engine throttle every 10 ms to hand the
torque over to the oncoming clutch, synchronize the engine with it, lock it and give the
throttle back to the driver, smoothly (low jerk) and with little clutch friction work.
Ten shift types (``"1-2"`` ... ``"5-6"``, ``"2-1"`` ... ``"6-5"``), power-on and power-off
(pedal 0), at the speeds of the shift schedule unless given.

## Action Space

``Box(-1, 1, (3,), float32)``. Values outside [-1, 1] are clipped; NaN, inf or a wrong shape
raise ``ValueError``. Three modes (``action_mode``):

- ``"absolute"`` (the classes' default): (CL1 force, CL2 force, throttle), ``x = clip((a + 0.9) / 1.9, 0, 1)``,
  force ``= clutch_force_max * x`` (N), throttle ``= x``; the dead band at the bottom makes
  "fully open" reachable without perfect precision. ``action_from_commands`` inverts it.
- ``"delta"``: (CL1, CL2, throttle); each step adds ``a * 300 N`` to each force and ``a * 0.05``
  to the throttle (clipped to their ranges): the zero action holds the current commands.
- ``"shift"`` (the registered task's): the shift's own frame, (off-going force rate, oncoming
  force rate, throttle intervention), made for learning from scratch. Each force action moves its applied force by
  ``a * 300 N`` per step (clipped to [0, ``clutch_force_max``]): the zero action holds, a held
  negative action opens the clutch fully, and how gently a clutch engages is how small the
  action is. The throttle action is an engine intervention with a wide "none" band: for
  ``|a| <= 0.5`` the throttle returns to exactly the pedal at 0.02 per step (the torque
  hand-back to the driver); above it the target rises linearly to 1 at ``a = 1``, below it
  falls to 0 at ``a = -1``, and the throttle moves toward that target at up to 0.1 per step.
  So a noisy policy still reaches the exact "open", "clamped" and "handed back" states the
  success test asks for. ``shift_action_from_commands`` maps force and throttle commands to
  these actions (``baselines.shift_frame.InShiftFrame`` runs the paper controller so).
  One policy serves odd-to-even and even-to-odd shifts alike; the CL1/CL2 truth stays in ``info``.

The applied forces and throttle are in ``info`` (``F1``, ``F2``, ``throttle``).

## Observation Space

``Box(LOW, HIGH, (18,), float32)``: what a transmission control unit measures, scaled to
order one and clipped into finite bounds (``ddct_gym.observation`` holds the layout):

| index | name | meaning | scale |
|---|---|---|---|
| 0 | omega_e | engine speed | 733 rad/s |
| 1, 2 | omega_cl1, omega_cl2 | clutch disc speeds | 733 rad/s |
| 3, 4 | slip1, slip2 | flywheel minus disc speed | 314 rad/s |
| 5 | v | vehicle speed | 40 m/s |
| 6 | accel | measured acceleration | 5 m/s^2 |
| 7 | T_e_est | engine torque estimate (engine map at speed and throttle; not the true torque) | 200 N m |
| 8, 9 | F1, F2 | applied clutch forces | 6000 N |
| 10, 11 | throttle, pedal | applied throttle, driver's pedal | 1 |
| 12, 13 | ratio_old, ratio_new | overall ratios of old and new gear | 15 |
| 14 | direction | +1 upshift, -1 downshift | 1 |
| 15 | time | time since the shift command | 2 s |
| 16, 17 | T_cl1_est, T_cl2_est | clutch torque capacities from the nominal friction model | 200 N m |

In ``action_mode="shift"`` the observation is ``Box(SHIFT_LOW, SHIFT_HIGH, (21,), float32)`` in
the shift's frame: the same entries with the clutch pairs as off-going and oncoming (indices 1-4,
8-9 and 16-17 become ``omega_off, omega_on, slip_off, slip_on, F_off, F_on, T_off_est,
T_on_est``), and three more that a control unit derives: ``locked_off`` and ``locked_on`` (18,
19: 1 while that clutch is locked) and ``jerk`` (20: the change of the measured acceleration
over the step, 50 m/s^3).

With ``thermal`` on, the observation gains two entries at its end (20 in the CL1/CL2 frame, 23
in the shift frame): ``temp_cl1_est``, ``temp_cl2_est`` (``temp_off_est``, ``temp_on_est`` in the
shift frame), each clutch's interface temperature as the control unit estimates it (300 C): the
same thermal network on its nominal parameters, fed each step by the friction work it computes
from the applied forces, its nominal friction model and the slip speeds (``thermal.estimated_work``).
It knows the start temperatures; it drifts from the truth (``info``) as the friction does from
nominal (randomized friction, fade). An opt-in extension: the default observation, and every
shipped agent's, stays the 18 (21) entries above.

Never observed: the true mass, friction coefficients, friction radii, grade, engine torque
error (``engine_torque_factor``) or actuator settings. Optional Gaussian sensor
noise (``obs_noise``, in observation units, on the measured entries 0-6) and a one-step
measurement delay (``obs_delay``), both off by default.

## Rewards

Per step: ``-(w_jerk * min((J / 10)^2, jerk_cap) + w_work * dW / 1 kJ + w_time
+ w_comfort * [|J| > comfort_jerk] + w_peak * d(min(max(peak - comfort_jerk, 0), peak_cap))
+ w_whole * d(min(peak, whole_cap)))``,
plus ``success_bonus`` on success and ``-failure_penalty`` on failure, plus the progress term
``gamma * Phi(s') - Phi(s)`` (``RewardWeights.progress``, default 0, off; discount ``progress_discount``).
The potential is
``Phi = -progress * (|s_on| / 314 rad/s + 0.1 [oncoming clutch not locked]
+ 0.05 [locked] (|throttle - pedal| + F_off / clutch_force_max))``, with ``s_on`` the oncoming
slip: 0 with the oncoming clutch locked, the off-going force at 0 and the throttle at the pedal
(the shift mode's bands reach both exactly; a success state allows 60 N and 0.02, so ``Phi`` is
then within ``0.0015 * progress`` of 0). Over an episode the term sums to
``gamma^T Phi(s_T) - Phi(s_0)`` (potential-based shaping, Ng, Harada and Russell 1999), so
among successful shifts it ranks returns as the unshaped reward does (to that bound), and a
failed shift pays extra for how far from synchronized it ended.
``J`` is the jerk (change of acceleration over the 10 ms step, m/s^3), ``dW`` the
clutch friction work of the step (J), ``peak`` the shift's peak |jerk| so far: the peak term
(``comfort_peak``, default 0, off) charges the rise of the peak above the comfort bound, so that
over a shift it sums to ``w_peak`` times the (capped, ``comfort_peak_cap`` 10 m/s^3) excess of the
judged peak, whichever step caused it. The whole-peak term (``peak_jerk``, default 0, off) charges
the rise of the peak itself (up to ``peak_jerk_cap``, 100 m/s^3), so that over a shift it sums to
``w_whole`` times the judged peak: the return then ranks shifts as ``friction work + lambda *
peak jerk`` does (``lambda = peak_jerk / friction_work``, in kJ per m/s^3), the cost
``baselines.tempo_oracle`` allocates by. The temperature term (``RewardWeights.temperature``, per C,
default 0, off; it needs ``thermal``) likewise charges the rise of the episode's peak interface
temperature above ``temperature_threshold_c`` (250 C, capped at ``temperature_cap_c`` 100 C above
it), in ``info["reward_temperature"]``. Defaults (``RewardWeights``): 0.02, 0.2, 0.01, 0.1,
cap 25, bonus 5, penalty 150, comfort threshold ``comfort_jerk`` 10 m/s^3 (the comfort bound; a
lower one trains with a margin below it). The worst cumulative step cost of a slow (2 s) success is
200 x (0.02 x 25 + 0.01 + 0.1) + 0.2 x W/kJ = 122 + 0.2 W/kJ, below the failure penalty for
any W up to 140 kJ (a shift dissipates a few kJ); ``RewardWeights.worst_success_cost`` gives it for
any weights, the peak term included. Every component is in ``info``
(``reward_jerk``, ``reward_work``, ``reward_time``, ``reward_comfort``, ``reward_progress``,
``reward_terminal``, ``reward_temperature``).

## Episode End

Termination with success once the oncoming clutch is locked, the off-going force is below
1 % of ``clutch_force_max`` and the throttle is within 0.02 of the pedal, all held for
200 ms (``shift_duration`` is the time at which that window began). Termination with
failure on engine stall (< 250 rpm), over-rev (> 7000 rpm), or at 2.0 s without success:
time is observed, so the limit is a termination, not a truncation. A ``max_episode_steps``
given to the vector env truncates as usual.

The env refuses what it cannot simulate honestly. ``step`` before the first ``reset`` raises
``ResetNeededError`` (a ``gymnasium.error.ResetNeeded`` and a ``RuntimeError``), in the single
and the vector env; so does ``step`` on the single env after its episode has terminated (the
vector env resets ended sub-envs itself). A start the old clutch cannot hold is refused:
``reset`` raises ``ValueError`` naming the torque the old gear's clutch must carry and its
capacity at ``clutch_force_max`` (static friction), e.g. ``{"shift": "3-4", "pedal": 1.0,
"params": {"mu_kinetic": 0.05, "mu_static": 0.05}}`` (191 N m against 58 N m); the start is
never silently begun slipping. The sub-envs of that reset then need a new ``reset``. The
default and the wide randomization and the shipped suites never hit it
(``tests/test_env_input_checks.py`` resets every suite scenario and the ranges' extreme corners).

## Info

The truth in SI units (arrays with ``_key`` masks in the vector env, Python scalars in the
single env): ``omega_e, omega_in, omega_cl1, omega_cl2, omega_out, omega_w`` (rad/s), ``v``
(m/s), ``accel`` (m/s^2), ``jerk`` (m/s^3), ``T_e, T_in, T_cl1, T_cl2, T_out`` (N m), ``F1, F2``
(N), ``throttle``, ``lock`` (0 none, 1, 2), ``friction_work1, friction_work2, friction_work``
(cumulative, J), ``peak_jerk`` (so far), ``time`` (s), ``phase`` (0 old clutch locked, 1 neither,
2 new clutch locked), ``success``, the reward components, the scenario's ``pedal``,
``ratio_old``, ``ratio_new``, ``direction``, ``gear_odd``, ``gear_even``, ``shift``, and
``shift_duration`` (s) once the episode has ended.

``mu_cl1``, ``mu_cl2``: each clutch's kinetic friction coefficient now, the episode's
``mu_kinetic`` times its fade and slip-speed factors (``ddct_gym.friction``), which the next step
uses. With ``thermal`` on, also ``temp_cl1``, ``temp_cl2`` (each clutch's interface temperature, C),
``heat_stored`` (heat stored in the thermal network since reset, J) and ``heat_lost`` (heat given
to the ambient since reset, J): ``friction_work = heat_stored + heat_lost`` to rounding in every
episode (``ddct_gym.thermal``; docs/physics.md, Clutch heat).

## Arguments

``gymnasium.make("DDCTShift-v0", ...)`` / ``gymnasium.make_vec("DDCTShift-v0", num_envs=N, ...)``
build the registered task: the classes with ``TASK_KWARGS``, i.e. ``action_mode="shift"``,
``randomize="default"`` and ``reward_weights=TASK_REWARD_WEIGHTS`` (the defaults below plus the
progress potential at 300, undiscounted, and the peak term at 5), which PPO learns from random
weights (docs/environment.md, The registered task).
Arguments given override them; ``randomize=False`` gives the paper's car. ``DDCTShiftEnv`` and
``DDCTShiftVectorEnv`` built directly keep the bare defaults listed here (the absolute mode, the
nominal car, no shaping), which the fixed suites and the evaluation use.

- ``params``: nominal ``DDCTParams`` or a dict of its fields (default: the paper's Table 1
  plus the assumed values).
- ``shifts``, ``pedal_range``: the scenario distribution of ``reset`` (default: all ten
  shifts, pedal uniform in [0, 1]); ``randomize``: domain randomization, off by default;
  True or ``"default"`` is ``Randomization()`` (mass +-15 %, friction +-20 %, static
  friction 0-25 % above kinetic, grade -0.05..0.08 rad), ``"wide"`` is ``Randomization.wide()``
  (also the static-to-kinetic friction ratio up to 30 %, each clutch's friction radius, an
  engine torque error the observation's ``T_e_est`` does not see, clutch actuator lag and
  rate limit, sensor noise), or a
  ``Randomization`` or a dict of its ranges (``ddct_gym.scenarios.Randomization`` documents
  each factor's range and physical reason).
- ``power_off_share``: the share of drawn scenarios with the pedal at 0 exactly (power-off
  shifts), the rest uniform in ``pedal_range``; 0 by default.
- ``speed_spread``: the drawn speed at the shift command is the schedule's times a factor
  uniform in [1 - spread, 1 + spread]; 0 (the schedule's speed) by default. Shifts as cars
  meet them (``ddct_gym.scenarios.REALISTIC``, the ``realistic`` suites) are
  ``randomize="wide", power_off_share=0.2, speed_spread=0.1``.
- ``replay_hard`` (vector env only): the share of autoresets that start again a shift that
  recently failed or peaked above the reward's ``comfort_jerk``, each at most three times (a
  pool of the last 256 such shifts, ``ddct_gym.scenarios.HardShiftReplay``), for training on
  the distribution's rare hard corners; 0 (off) by default. With it on, a sub-env's sequence of scenarios depends on the
  others' outcomes, so the vector env no longer equals single envs.
- ``action_mode``: ``"absolute"``, ``"delta"`` or ``"shift"``.
- ``reward_weights``: a ``RewardWeights`` or a dict of its fields.
- ``obs_noise``, ``obs_delay``: sensor noise std (observation units) and one-step delay.
- ``actuators``: optional ``ActuatorConfig`` or a dict of its fields (clutch lag and rate
  limit, engine lag).
- ``thermal``: the clutch thermal network (``ddct_gym.thermal``): False (default, off), True
  (``ThermalParams()``), a ``ThermalParams`` or a dict of its fields. It reads the friction
  work, and its interface temperatures fade the friction above ``DDCTParams.fade_onset_c``
  (``ddct_gym.friction``): below the onset every other figure is the same with it on, to the
  bit. It adds the control unit's temperature estimates to the observation (Observation
  Space). Off by default, so that the default observation and every shipped agent stay as they
  are, and since it costs more than 5 % of a step (docs/physics.md, Friction, gives the
  measured cost; ``benchmarks/bench_env.py --thermal``).
- ``clutch_temperature_range``: each clutch's start temperature drawn uniform in (low, high), C,
  where a reset's options give none (None, the default: ``ThermalParams.start_c``).
- ``render_mode``: ``"rgb_array"`` draws the shift so far (speeds, forces, jerk).

Every argument is checked at construction: a wrong type, a dict with unknown keys, NaN or
an out-of-range value raises ``ValueError`` naming the argument (or the field). NumPy
scalars are accepted wherever numbers are.

``reset(seed=..., options={...})`` takes a scenario: ``shift``, ``speed_kmh``, ``pedal``,
``grade`` (rad), ``params`` (a dict of ``DDCTParams`` overrides), ``actuators`` (a dict with
``clutch_time_constant`` and/or ``clutch_rate_limit`` for this episode), ``obs_noise``
(this episode's sensor noise std) and ``clutch_temperature`` (the thermal network's start, C:
one number for every node of both clutches or a pair (CL1, CL2), the centre plate at the pair's
mean; finite and within -40..400 C; default ``ThermalParams.start_c`` = 70 C, the ambient 25 C;
checked and without effect while ``thermal`` is off); unspecified parts are drawn, or are the
env's own. The
vector env also takes ``options={"scenarios": [one dict per sub-env]}`` and a list of seeds;
sub-env i is seeded with ``seed + i`` and equals a single env seeded so (to rounding where
only some sub-envs' scenarios set ``actuators``: with actuator dynamics on any sub-env, all
run the actuated physics substeps). The vector env's ``set_distribution`` and
``set_reward_weights`` change the scenario distribution of later resets and the reward
weights of later steps (for curricula).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ddct_gym import observation as ob
from ddct_gym.driveline import SIGNALS, ActuatorConfig, Driveline, StartError
from ddct_gym.friction import ClutchFriction
from ddct_gym.kernels import clip
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams, real_number, with_overrides
from ddct_gym.scenarios import SHIFTS, WIDE, HardShiftReplay, Randomization, Scenario, ScenarioDistribution, parse_shift
from ddct_gym.shield import Measured as ShieldMeasured
from ddct_gym.shield import NominalModel, Shield, shield_argument
from ddct_gym.shield import project as shield_project
from ddct_gym.thermal import INTERFACE_COLUMNS, ThermalNetwork, ThermalParams, estimated_work, start_temperatures

CONTROL_DT = 0.01  # s
EPISODE_LIMIT = 2.0  # s
SUCCESS_HOLD_STEPS = 20  # 200 ms
COMFORT_JERK = 10.0  # m/s^3
ACTION_MODES = ("absolute", "delta", "shift")
DELTA_FORCE = 300.0  # N per step at |a| = 1
DELTA_THROTTLE = 0.05
# action_mode="shift": wide bands that make "open", "clamped" and "no intervention" easy to hit,
# and command ramps as a control unit's setpoint shaping does.
SHIFT_FORCE_RATE = 300.0  # N per 10 ms step at |a| = 1: the force actions are rates
SHIFT_NO_INTERVENTION = 0.5  # |throttle action| at or below this: the throttle returns to the pedal
SHIFT_THROTTLE_RATE = 0.1  # per 10 ms step: how fast an engine intervention moves the throttle
SHIFT_HAND_BACK_RATE = 0.02  # per 10 ms step: how fast the throttle returns to the pedal
SLIP_SCALE = ob.SCALE[ob.INDEX["slip1"]]  # rad/s: the progress potential's slip unit
PROGRESS_LOCK = 0.1  # the potential's distance of an unlocked oncoming clutch (slip units)
PROGRESS_HAND_BACK = 0.05  # ... per unit of throttle off the pedal and of off-going force / max, once locked


@dataclass(frozen=True)
class RewardWeights:
    """Reward weights (see the module docstring, Rewards)."""

    jerk: float = 0.02
    friction_work: float = 0.2
    time: float = 0.01
    comfort: float = 0.1
    jerk_cap: float = 25.0
    success_bonus: float = 5.0
    failure_penalty: float = 150.0
    progress: float = 0.0
    progress_discount: float = 0.99
    comfort_jerk: float = COMFORT_JERK  # m/s^3: the comfort term counts steps above this
    comfort_peak: float = 0.0  # per m/s^3 of the shift's peak |jerk| above comfort_jerk, charged as it rises
    comfort_peak_cap: float = 10.0  # m/s^3: the peak excess that comfort_peak charges at most
    peak_jerk: float = 0.0  # per m/s^3 of the shift's whole peak |jerk|, charged as it rises
    peak_jerk_cap: float = 100.0  # m/s^3: the peak that peak_jerk charges at most
    temperature: float = 0.0  # per C of the episode's peak interface temperature above temperature_threshold_c
    temperature_threshold_c: float = 250.0  # C: the fade onset of the default facing
    temperature_cap_c: float = 100.0  # C: the excess that temperature charges at most
    shield: float = 0.0  # per unit of the shield's projection distance (info["shield_delta"]); needs shield

    def temperature_excess(self, peak_c: np.ndarray) -> np.ndarray:
        """The part of a peak interface temperature (C) that the temperature term charges."""
        return np.minimum(np.maximum(peak_c - self.temperature_threshold_c, 0.0), self.temperature_cap_c)

    def peak_excess(self, peak: np.ndarray) -> np.ndarray:
        """The part of a peak |jerk| (m/s^3) that the peak term charges: above ``comfort_jerk``,
        at most ``comfort_peak_cap``."""
        return np.minimum(np.maximum(peak - self.comfort_jerk, 0.0), self.comfort_peak_cap)

    def worst_success_cost(self, friction_work: float = 100e3) -> float:
        """The most a successful shift can pay in step costs: 2 s of the capped jerk, the comfort
        and time costs, the capped peak excess, and ``friction_work`` J of friction work. A
        failure penalty above it keeps failing the most expensive outcome."""
        steps = round(EPISODE_LIMIT / CONTROL_DT)
        return (steps * (self.jerk * self.jerk_cap + self.time + self.comfort)
                + self.comfort_peak * self.comfort_peak_cap + self.peak_jerk * self.peak_jerk_cap
                + self.temperature * self.temperature_cap_c
                + self.friction_work * friction_work * 1e-3)

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            try:
                number = real_number(value, f"RewardWeights.{name}")
            except ValueError:
                number = float("nan")
            if not number >= 0:
                raise ValueError(f"RewardWeights.{name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, number)
        if not 0.0 < self.progress_discount <= 1.0:
            raise ValueError(f"RewardWeights.progress_discount must be in (0, 1], got {self.progress_discount!r}")
        worst = self.worst_success_cost() + self.failure_penalty + self.success_bonus + self.progress
        if not math.isfinite(worst):
            raise ValueError(f"RewardWeights {self}: weights this large overflow a shift's reward to -inf; scale "
                             "them down")


# The task as registered: what ``gymnasium.make("DDCTShift-v0")`` builds with no arguments (the
# module docstring, Arguments). The classes' own defaults stay the bare contract.
TASK_REWARD_WEIGHTS = RewardWeights(progress=300.0, progress_discount=1.0, comfort_peak=5.0)
TASK_KWARGS: dict[str, Any] = {"action_mode": "shift", "randomize": "default",
                               "reward_weights": dataclasses.asdict(TASK_REWARD_WEIGHTS)}


class ResetNeededError(gym.error.ResetNeeded, RuntimeError):
    """``step`` without a state to simulate: before the first ``reset``, after a ``reset`` that
    failed on an impossible start, or (single env) after the episode ended."""


def _fields_of(cls: type, value: Mapping[str, Any], argument: str) -> Any:
    """``cls(**value)`` for a dict argument; unknown keys raise ``ValueError`` naming them."""
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(value) - set(known), key=repr)
    if unknown:
        raise ValueError(f"{argument}: unknown key(s) {unknown}; known: {', '.join(known)}")
    try:
        return cls(**value)
    except ValueError as e:
        raise ValueError(f"{argument}: {e}") from e


def _dataclass_argument(value: Any, cls: type, argument: str, from_dict: Any) -> Any:
    """None (``cls()``), a ``cls`` instance, or a dict that ``from_dict`` converts; else a
    ``ValueError`` naming ``argument``."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        try:
            return from_dict(dict(value))
        except ValueError as e:
            message = str(e)
            raise ValueError(message if message.startswith(f"{argument}:") else f"{argument}: {message}") from e
    raise ValueError(f"{argument} must be a {cls.__name__} or a dict of its fields, got {type(value).__name__}")


def params_argument(value: Any) -> DDCTParams:
    """The ``params`` argument: None (the defaults), a ``DDCTParams`` or a dict of its fields."""
    return _dataclass_argument(value, DDCTParams, "params", lambda d: with_overrides(DDCTParams(), d))


def reward_weights_argument(value: Any) -> RewardWeights:
    """The ``reward_weights`` argument: None (the defaults), a ``RewardWeights`` or a dict of its fields."""
    return _dataclass_argument(value, RewardWeights, "reward_weights",
                               lambda d: _fields_of(RewardWeights, d, "reward_weights"))


def randomize_argument(value: Any) -> Randomization | None:
    """The ``randomize`` argument: False or None (off), True or ``"default"`` (``Randomization()``),
    ``"wide"`` (``Randomization.wide()``), a ``Randomization`` or a dict of its ranges."""
    if value is None or (isinstance(value, (bool, np.bool_)) and not value):
        return None
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, str) and value == "default"):
        return Randomization()
    if isinstance(value, str) and value == "wide":
        return WIDE
    if isinstance(value, Randomization):
        return value
    if isinstance(value, Mapping):
        return _fields_of(Randomization, value, "randomize")
    raise ValueError("randomize must be True, False, None, 'default', 'wide', a Randomization or a dict of its "
                     f"ranges, got {value!r}")


def thermal_argument(value: Any) -> ThermalParams | None:
    """The ``thermal`` argument: False or None (off), True (``ThermalParams()``), a
    ``ThermalParams`` or a dict of its fields."""
    if value is None or (isinstance(value, (bool, np.bool_)) and not value):
        return None
    if isinstance(value, (bool, np.bool_)):
        return ThermalParams()
    if isinstance(value, ThermalParams):
        return value
    if isinstance(value, Mapping):
        return _fields_of(ThermalParams, value, "thermal")
    raise ValueError(f"thermal must be True, False, None, a ThermalParams or a dict of its fields, got {value!r}")


def actuators_argument(value: Any) -> ActuatorConfig | None:
    """The ``actuators`` argument: None, an ``ActuatorConfig`` or a dict of its fields."""
    if value is None or isinstance(value, ActuatorConfig):
        return value
    if isinstance(value, Mapping):
        return _fields_of(ActuatorConfig, value, "actuators")
    raise ValueError(f"actuators must be an ActuatorConfig or a dict of its fields, got {value!r}")


def _action_array(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a float array, else ``ValueError`` (ragged or non-numeric input)."""
    try:
        raw = np.asarray(action)
        if np.iscomplexobj(raw):  # float conversion would drop the imaginary part silently
            raise TypeError
        return np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"action must be a real numeric array of shape {shape}, got {action!r}") from None


def single_action(action: Any) -> np.ndarray:
    """A single env's action as a float array of shape (3,), else ``ValueError``."""
    a = _action_array(action, (3,))
    if a.shape != (3,):
        raise ValueError(f"action must have shape (3,), got {a.shape}")
    return a


def batch_action(action: Any, n: int) -> np.ndarray:
    """A batch of ``n`` actions as a float array of shape (n, 3), else ``ValueError`` (wrong
    shape, NaN or inf)."""
    shape = (3,) if n == 1 else (n, 3)
    a = _action_array(action, shape)
    if a.shape != (n, 3):
        raise ValueError(f"action must have shape {shape}, got {np.shape(action)}")
    if np.count_nonzero(np.isfinite(a)) < a.size:
        raise ValueError(f"action must be finite, got {action!r}")
    return a


def reset_needed(missing: list[int]) -> ResetNeededError:
    """The error of a step while sub-envs ``missing`` have no episode."""
    return ResetNeededError(f"sub-env(s) {missing} have no episode to step (never reset, or the last reset "
                            "failed): call reset() before step()")


def _seed_list(seed: Any, n: int) -> list[int | None]:
    """A vector reset's ``seed``: an int (sub-env i gets seed + i) or a list of ``n`` ints or
    None, else a ``ValueError``."""
    def is_seed(value: Any) -> bool:
        return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)) and value >= 0

    if is_seed(seed):
        return [int(seed) + i for i in range(n)]
    if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence | np.ndarray):
        raise ValueError(f"seed must be an int >= 0, None or a list of {n} of them, got {seed!r}")
    seeds = list(seed)
    if len(seeds) != n or not all(s is None or is_seed(s) for s in seeds):
        raise ValueError(f"seed must be an int >= 0 or a list of {n} ints >= 0 (or None), got {seed!r}")
    return [None if s is None else int(s) for s in seeds]


def _integer(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# Float info block: the truth signals, the episode figures, the reward components and the
# scenario's constants. The observation is a fixed linear map of this block.
INFO_KEYS: tuple[str, ...] = (
    *SIGNALS, "jerk", "F1", "F2", "throttle", "lock", "friction_work1", "friction_work2", "friction_work",
    "peak_jerk", "time", "phase", "success",
    "reward_jerk", "reward_work", "reward_time", "reward_comfort", "reward_progress", "reward_terminal",
    "reward_temperature", "pedal", "ratio_old", "ratio_new", "direction", "mu_cl1", "mu_cl2",
)
_I = {k: i for i, k in enumerate(INFO_KEYS)}
_INT_KEYS = ("lock", "phase")
_BOOL_KEYS = ("success",)
_REWARD_SLICE = slice(_I["reward_jerk"], _I["reward_temperature"] + 1)
_N_SIG = len(SIGNALS)
_MASK_KEYS = tuple(f"_{k}" for k in (*INFO_KEYS, "gear_odd", "gear_even", "shift"))
_SHIFT_NAMES = np.array(SHIFTS, dtype=object)
THERMAL_KEYS = ("temp_cl1", "temp_cl2", "heat_stored", "heat_lost")  # info with thermal=True
# info with a shield: shield_reason holds bit i for ddct_gym.shield.REASONS[i]
SHIELD_KEYS = ("shield_active", "shield_reason", "shield_delta", "shield_interventions", "reward_shield")
# phase by [old clutch, lock]: 0 old gear locked, 1 neither, 2 new gear locked
_PHASE = np.array([[0, 0, 0], [1, 0, 2], [1, 2, 0]], dtype=float)
_PHASE_FLAT = _PHASE.ravel()  # at 3 * old clutch + lock: one take instead of a 2-D fancy index
# Columns the env derives beside the info block (ShiftCore._block): the scaled slips, the lock
# flags and the scaled temperature estimates of CL1 and CL2, so that the whole observation is
# one gather from the block.
_SLIPS = slice(len(INFO_KEYS), len(INFO_KEYS) + 2)
_LOCKED = slice(len(INFO_KEYS) + 2, len(INFO_KEYS) + 4)
_TEMPS = slice(len(INFO_KEYS) + 4, len(INFO_KEYS) + 6)
_BLOCK_WIDTH = len(INFO_KEYS) + 6
_CLUTCHES = np.array([1.0, 2.0])
# The signals, jerk, applied forces, throttle, lock and clutch works are consecutive in the
# block, so that one concatenate fills them.
assert [_I[k] for k in ("jerk", "F1", "F2", "throttle", "lock", "friction_work1", "friction_work2")] == \
    list(range(_N_SIG, _N_SIG + 7))
assert _I["omega_cl1"] + 1 == _I["omega_cl2"] and _I["peak_jerk"] == _I["friction_work"] + 1


def _observation_map(torque_per_newton: np.ndarray, frame: tuple[int, int] | None = None,
                     thermal: bool = False) -> np.ndarray:
    """Matrix P with scaled observation = info block @ P: what the TCU measures.

    ``frame=None``: the CL1/CL2 layout (``ob.NAMES``). ``frame=(off, on)``: the shift's own
    layout (``ob.SHIFT_NAMES``) for off-going clutch ``off`` and oncoming clutch ``on``; its
    lock flags are not linear in the info block and stay zero here. The slips stay zero too:
    ``ShiftCore._observe`` sets them as one rounded difference, since a product's two-term sum
    rounds differently with the batch size in some BLAS kernels (and a locked clutch's slip must be 0).
    """
    names, scale, _, _ = ob.layout(frame is not None, thermal)
    clutches = (1, 2) if frame is None else frame
    p = np.zeros((len(INFO_KEYS), len(names)))
    direct = {"omega_e": "omega_e", "v": "v", "accel": "accel", "T_e_est": "T_e", "throttle": "throttle",
              "pedal": "pedal", "ratio_old": "ratio_old", "ratio_new": "ratio_new", "direction": "direction",
              "time": "time", "jerk": "jerk"}
    for dst, src in direct.items():
        if dst in names:
            p[_I[src], names.index(dst)] = 1.0
    for slot, k in enumerate(clutches):
        own = ("1", "2")[slot] if frame is None else ("_off", "_on")[slot]
        disc = names.index(f"omega_cl{own}" if frame is None else f"omega{own}")
        p[_I[f"omega_cl{k}"], disc] = 1.0
        p[_I[f"F{k}"], names.index(f"F{own}")] = 1.0
        p[_I[f"F{k}"], names.index(f"T_cl{own}_est" if frame is None else f"T{own}_est")] = torque_per_newton[k - 1]
    return p / scale


def _observation_gather(p: np.ndarray, frame: tuple[int, int] | None = None, thermal: bool = False
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Source column in the block and factor of each observation entry of map ``p``.

    Each column of ``p`` has one nonzero entry, so that ``info @ p`` is ``info[:, src] * factor``
    to the bit (the other terms add zeros): a gather and a product, far cheaper than the
    matrix product for a batch of one and still cheaper at thousands. The columns ``p`` leaves
    zero take the derived block columns (slips, lock flags, temperature estimates) with factor 1.
    """
    names = ob.layout(frame is not None, thermal)[0]
    clutches = (1, 2) if frame is None else frame
    derived = {"slip1": _SLIPS.start, "slip2": _SLIPS.start + 1,
               "temp_cl1_est": _TEMPS.start, "temp_cl2_est": _TEMPS.start + 1} if frame is None else {
        "slip_off": _SLIPS.start + clutches[0] - 1, "slip_on": _SLIPS.start + clutches[1] - 1,
        "locked_off": _LOCKED.start + clutches[0] - 1, "locked_on": _LOCKED.start + clutches[1] - 1,
        "temp_off_est": _TEMPS.start + clutches[0] - 1, "temp_on_est": _TEMPS.start + clutches[1] - 1}
    src, factor = np.zeros(len(names), dtype=np.int64), np.ones(len(names))
    for j, name in enumerate(names):
        rows = np.flatnonzero(p[:, j])
        if rows.size:
            (src[j],), factor[j] = rows, p[rows[0], j]
        else:
            src[j] = derived[name]
    return src, factor


def action_from_commands(force: np.ndarray, throttle: np.ndarray, force_max: float) -> np.ndarray:
    """Absolute-mode action (float32) that applies ``force`` (..., 2) in N and ``throttle``.

    Zero (or negative) force or throttle maps to -1, inside the dead band, so that it is
    exactly zero (float32 -0.9 lies just above the band's edge).
    """
    x = np.concatenate((np.asarray(force, dtype=float) / force_max, np.asarray(throttle, dtype=float)[..., None]), -1)
    return np.where(x > 0.0, clip(x, 0.0, 1.0) * 1.9 - 0.9, -1.0).astype(np.float32)


def shift_action_from_commands(force: np.ndarray, force_now: np.ndarray, throttle: np.ndarray,
                               pedal: np.ndarray) -> np.ndarray:
    """Shift-mode action (float32) that moves the applied forces ``force_now`` (..., 2) =
    (off-going, oncoming), N, toward ``force`` as fast as the rate allows, and sets the throttle
    target ``throttle`` for the driver's ``pedal`` (throttle = pedal maps to 0, the middle of
    the no-intervention band, so that a command held there tolerates action noise)."""
    u_force = clip((np.asarray(force, dtype=float) - np.asarray(force_now, dtype=float)) / SHIFT_FORCE_RATE,
                      -1.0, 1.0)
    u_force = np.where(np.asarray(force) <= 0.0, -1.0, u_force)  # open: always the full release rate
    thr, ped = np.asarray(throttle, dtype=float), np.asarray(pedal, dtype=float)
    rest = 1.0 - SHIFT_NO_INTERVENTION
    up = SHIFT_NO_INTERVENTION + rest * (thr - ped) / np.maximum(1.0 - ped, 1e-9)
    down = -SHIFT_NO_INTERVENTION - rest * (ped - thr) / np.maximum(ped, 1e-9)
    # within 0.005 of the pedal (well inside the success tolerance): no intervention
    u_throttle = np.where(np.abs(thr - ped) < 0.005, 0.0, np.where(thr > ped, up, down))
    return clip(np.concatenate((u_force, u_throttle[..., None]), -1), -1.0, 1.0).astype(np.float32)


def _normals(rngs: Sequence[np.random.Generator], which: Sequence[int]) -> np.ndarray:
    """One vector of standard normals per measured signal from each generator ``rngs[k]``, k in
    ``which``, filled into one array (as each generator's ``standard_normal(size)`` would draw)."""
    noise = np.empty((len(which), ob.MEASURED.size))
    for row, k in zip(noise, which, strict=True):
        rngs[k].standard_normal(out=row)
    return noise


@dataclass
class EpisodeStart:
    """What starting the driveline of a batch of episodes gives ``ShiftCore._begin``: the
    per-scenario columns of ``ShiftCore._episode_rows``, the driveline's initial commands, the
    start node temperatures (None with the thermal network off), each episode's name and shift index."""

    rows: tuple[np.ndarray, ...]
    init: dict[str, np.ndarray]
    clutch_c: np.ndarray | None
    names: list[str]
    shift_index: list[int]


class ShiftCore:
    """Batched episode logic of DDCTShift-v0 on one ``Driveline``: scenarios, actions,
    observation, reward, termination and info. The single env is the batch of one; the
    vector env adds autoreset. Holds no random generator: callers pass theirs.
    """

    episode_limit: ClassVar[float] = EPISODE_LIMIT  # s: the time limit, a failure
    step_limit: ClassVar[int] = round(EPISODE_LIMIT / CONTROL_DT)

    def __init__(self, num_envs: int, params: DDCTParams | Mapping[str, Any] | None = None,
                 shifts: Sequence[str] = SHIFTS, pedal_range: tuple[float, float] = (0.0, 1.0),
                 randomize: bool | str | Randomization | Mapping[str, Any] | None = False,
                 power_off_share: float = 0.0, speed_spread: float = 0.0, action_mode: str = "absolute",
                 reward_weights: RewardWeights | Mapping[str, Any] | None = None,
                 obs_noise: float = 0.0, obs_delay: bool = False,
                 actuators: ActuatorConfig | Mapping[str, Any] | None = None, substeps: int = 10,
                 thermal: bool | ThermalParams | Mapping[str, Any] | None = False,
                 clutch_temperature_range: tuple[float, float] | None = None,
                 shield: bool | Shield | Mapping[str, Any] | None = False) -> None:
        if not isinstance(action_mode, str) or action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        try:
            noise = real_number(obs_noise, "obs_noise")
        except ValueError:
            noise = float("nan")
        if not noise >= 0:
            raise ValueError(f"obs_noise must be a finite number >= 0, got {obs_noise!r}")
        obs_noise = noise
        if not isinstance(obs_delay, (bool, np.bool_)):
            raise ValueError(f"obs_delay must be True or False, got {obs_delay!r}")
        substeps = _integer(substeps, "substeps", 1)
        if isinstance(shifts, str):
            shifts = (shifts,)
        rnd = randomize_argument(randomize)
        self.num_envs = n = int(num_envs)
        self.params = params_argument(params)
        self.distribution = ScenarioDistribution(shifts, pedal_range, rnd, power_off_share, speed_spread,
                                                 clutch_temperature_range)
        self.action_mode = action_mode
        self.reward_weights = reward_weights_argument(reward_weights)
        self.obs_noise = float(obs_noise)
        self.obs_delay = bool(obs_delay)
        self.actuators = actuators_argument(actuators)
        self.driveline = Driveline(n, self.params, CONTROL_DT, substeps, self.actuators)
        if not self.driveline.reference:
            # A drawn car is a step-matrix group of its own: it runs the per-vehicle products,
            # the faster path there, and nominal cars keep the grouped ones.
            self.driveline.use_per_vehicle_products("non-nominal")
        thermal_params = thermal_argument(thermal)
        # The thermal network reads the friction work; its interface temperatures set the fade
        # of the friction, which stays 1 below the onset (the default start is far below it).
        self.thermal = None if thermal_params is None else ThermalNetwork(n, thermal_params, CONTROL_DT)
        # the control unit's estimate: the same network on its nominal parameters, fed by estimated_work
        self.estimate = None if thermal_params is None else ThermalNetwork(n, thermal_params, CONTROL_DT)
        self._thermal_work = np.zeros((n, 2))  # per-clutch friction work at the last thermal step, J
        self.friction = ClutchFriction(n, self.params)
        # the coefficients move with temperature (thermal on) or slip speed (a table)
        self._friction_moves = self.thermal is not None or bool(self.params.slip_speed_nodes_rad_s)
        if self.reward_weights.temperature and self.thermal is None:
            raise ValueError("reward_weights.temperature charges the interface temperature: it needs thermal=True")
        self._peak_temp = np.zeros(n)  # the episode's peak interface temperature (C)
        self._faded = True  # some coefficient may be off its parameters' value (False: none is)
        self.force_max = self.params.clutch_force_max
        kinetic = self.params.n_surfaces * self.params.mu_kinetic
        self._nominal_torque_per_newton = kinetic * np.array(
            [self.params.friction_radius_cl1, self.params.friction_radius_cl2])
        self._begin_shield(shield)
        self.framed = action_mode == "shift"
        observed_heat = self.thermal is not None
        # gather tables of the observation by old clutch (CL1, CL2); one frame without the shift frame
        frames = ((1, 2), (2, 1)) if self.framed else (None, None)
        gathers = [_observation_gather(_observation_map(self._nominal_torque_per_newton, f, observed_heat), f,
                                       observed_heat) for f in frames]
        self._gather_src = np.stack([g[0] for g in gathers])
        self._gather_factor = np.stack([g[1] for g in gathers])
        _, _, self._obs_low, self._obs_high = ob.layout(self.framed, observed_heat)
        size = self._obs_low.size
        self._rows = np.arange(n)
        self._obs = np.zeros((n, size), dtype=np.float32)
        self._prev_obs = np.zeros((n, size), dtype=np.float32)
        self._potential = np.zeros(n)
        # The info block and the derived columns in one buffer: flat indices into it (set per
        # episode) pick each sub-env's observation entries, oncoming slip and off-going force.
        self._block = np.zeros((n, _BLOCK_WIDTH))
        self._block_flat = self._block.reshape(-1)
        self._info = info = self._block[:, :len(INFO_KEYS)]
        self._obs_src = np.zeros((n, size), dtype=np.int64)
        self._obs_factor = np.ones((n, size))
        self._on_disc_src = np.zeros(n, dtype=np.int64)
        self._off_force_src = np.zeros(n, dtype=np.int64)
        self._phase_base = np.zeros(n, dtype=np.int64)  # 3 * old clutch, the row of _PHASE
        self._col = {k: info[:, i] for k, i in _I.items()}
        dl = self.driveline
        self._accel_before = info[:, _I["accel"]:_I["accel"] + 1]
        self._accel_after = dl.signals[:, _I["accel"]:_I["accel"] + 1]
        self._filled = info[:, :_I["friction_work2"] + 1]
        self._filled_from = (dl.signals, None, dl.force, dl.throttle[:, None], dl.lock[:, None], dl.friction_work)
        self._omega_in = info[:, _I["omega_in"]:_I["omega_in"] + 1]
        self._discs = info[:, _I["omega_cl1"]:_I["omega_cl2"] + 1]
        self._lock_col = info[:, _I["lock"]:_I["lock"] + 1]
        self._rewards = info[:, _REWARD_SLICE]
        self.pedal = np.zeros(n)
        self.new_clutch = np.ones(n, dtype=np.int8)
        self.old_clutch = np.ones(n, dtype=np.int8)
        self._off_col = np.zeros(n, dtype=np.int64)  # force column of the off-going clutch
        self._off_src = np.zeros(n, dtype=np.int64)  # ... flat in the (N, 3) commands
        self.shift_index = np.zeros(n, dtype=np.int64)
        self.scenarios: list[Any] = [None] * n
        self._prev_work = np.zeros(n)
        self._peak = self._col["peak_jerk"]
        self._hold = np.zeros(n, dtype=np.int64)
        self.duration = np.full(n, self.episode_limit)
        self._cmd = np.zeros((n, 3))  # forces and throttle, in one array for one product per step
        self._cmd_flat = self._cmd.reshape(-1)
        self._cmd_force, self._cmd_throttle = self._cmd[:, :2], self._cmd[:, 2]
        self._cmd_scale = np.array([self.force_max, self.force_max, 1.0])
        self._init_force = np.zeros((n, 2))  # the reset commands, for initial_action
        self._init_throttle = np.zeros(n)
        # stall and over-rev limits per sub-env: a scenario's params may override them
        everyone = np.ones(n, dtype=bool)
        everyone.flags.writeable = False
        self._masks = dict.fromkeys(_MASK_KEYS + (tuple(f"_{k}" for k in THERMAL_KEYS) if self.thermal else ())
                                    + (tuple(f"_{k}" for k in SHIELD_KEYS) if self.shield else ()), everyone)
        self._gears = np.zeros((2, n), dtype=np.int64)  # odd and even gear of each episode
        self._shift_names = np.full(n, SHIFTS[0], dtype=object)
        self._stall = np.full(n, self.driveline.engine.stall_speed)
        self._overrev = np.full(n, self.driveline.engine.overrev_speed)
        self._noise = np.full(n, self.obs_noise)  # sensor noise std of each episode
        self._any_noise = self.obs_noise > 0
        self._engine_factor = np.ones(n)  # true engine torque over the map's, per episode
        self._engine_scaled = False
        self._started = np.zeros(n, dtype=bool)  # reset done (and not failed) per sub-env
        self._all_started = False

    def set_distribution(self, shifts: Sequence[str] | None = None, pedal_range: tuple[float, float] | None = None,
                         randomize: bool | str | Randomization | Mapping[str, Any] | None = None,
                         power_off_share: float | None = None, speed_spread: float | None = None) -> None:
        """Change the scenario distribution that later resets draw from (None keeps a part)."""
        d = self.distribution
        rnd = d.randomization if randomize is None else randomize_argument(randomize)
        if isinstance(shifts, str):
            shifts = (shifts,)
        self.distribution = ScenarioDistribution(d.shifts if shifts is None else shifts,
                                                 d.pedal_range if pedal_range is None else pedal_range, rnd,
                                                 d.power_off_share if power_off_share is None else power_off_share,
                                                 d.speed_spread if speed_spread is None else speed_spread,
                                                 d.clutch_temperature_range)

    def set_reward_weights(self, weights: RewardWeights) -> None:
        """Use ``weights`` (a ``RewardWeights`` or a dict of its fields) from the next step on
        (the progress potential restarts from now)."""
        if weights is None:
            raise ValueError("reward weights must be a RewardWeights or a dict of its fields, got None")
        weights = reward_weights_argument(weights)
        if weights.temperature and self.thermal is None:
            raise ValueError("reward_weights.temperature charges the interface temperature: it needs thermal=True")
        if weights.shield and self.shield is None:
            raise ValueError("reward_weights.shield charges the shield's projection distance: it needs shield=True")
        self.reward_weights = weights
        self._potential[:] = self._progress_potential(slice(None))

    # ------------------------------------------------------------------ reset
    def reset(self, idx: np.ndarray, rngs: Sequence[np.random.Generator],
              options: Sequence[Mapping[str, Any] | None], given: Sequence[Scenario | None] | None = None) -> None:
        """Draw and start the scenarios of sub-environments ``idx`` (one rng and options each);
        where ``given`` holds a scenario, start that one instead of drawing."""
        scen = [self.distribution.draw(rngs[k], self.params, options[k]) if given is None or given[k] is None
                else given[k] for k in range(len(idx))]
        self._begin(idx, scen, self._start(idx, scen), rngs)

    def _episode_rows(self, scen: Sequence[Any], gears: Sequence[tuple[int, int, int, int]]) -> tuple[np.ndarray, ...]:
        """Every per-scenario number in one pass, then one array per column: pedal, stall and
        over-rev speeds (rpm), engine torque factor, sensor noise, clutch lag and rate limit, odd
        and even gear, old and new clutch, for scenarios ``scen`` with ``gears`` (odd, even,
        old clutch, new clutch) each."""
        base = self.actuators
        base_tau = 0.0 if base is None else base.clutch_time_constant
        base_rate = None if base is None else base.clutch_rate_limit
        rows = []
        for s, g in zip(scen, gears, strict=True):
            p = s.params
            rate = s.actuators.get("clutch_rate_limit", base_rate)
            rows.append((s.pedal, p.engine_stall_rpm, p.engine_overrev_rpm, p.engine_torque_factor,
                         self.obs_noise if s.obs_noise is None else s.obs_noise,
                         s.actuators.get("clutch_time_constant", base_tau), np.inf if rate is None else rate, *g))
        return tuple(np.array(rows, dtype=float).reshape(-1, 11).T)

    def _start(self, idx: np.ndarray, scen: Sequence[Scenario]) -> EpisodeStart:
        """Start the driveline of ``idx`` in the quasi-steady state before each shift."""
        shifts = [parse_shift(s.shift) for s in scen]
        for s, sh in zip(scen, shifts, strict=True):
            p = s.params
            rpm = s.speed / p.wheel_radius * p.ratio(sh.old_gear) / RPM_TO_RAD_S
            if not p.engine_stall_rpm <= rpm <= p.engine_overrev_rpm:
                raise ValueError(f"scenario {s.shift} at speed_kmh={s.speed_kmh:g} starts the engine at {rpm:.0f} rpm, "
                                 f"outside {p.engine_stall_rpm:g}..{p.engine_overrev_rpm:g} rpm")
        rows = self._episode_rows(scen, [(sh.odd_gear, sh.even_gear, sh.old_clutch, sh.new_clutch) for sh in shifts])
        odd, even, old_clutch = (rows[k].astype(np.int64) for k in (7, 8, 9))
        speed = np.array([s.speed for s in scen])
        dl = self.driveline
        clutch_c, fade = self._begin_heat(idx, scen)
        try:
            init = dl.reset(odd_gear=odd, even_gear=even, locked_clutch=old_clutch, speed=speed, throttle=rows[0],
                            params=[s.params for s in scen], index=idx, friction_scale=fade)
        except StartError as e:
            self._started[idx] = self._all_started = False
            s = scen[e.position]
            p = s.params
            radius = p.friction_radius_cl1 if e.clutch == 1 else p.friction_radius_cl2
            raise ValueError(
                f"impossible start: scenario {s.shift} at pedal {s.pedal:g} and speed_kmh={s.speed_kmh:g}: the old "
                f"gear's clutch CL{e.clutch} must carry a torque of {e.torque:.1f} N m, but its capacity at "
                f"clutch_force_max ({p.clutch_force_max:g} N, mu_static {p.mu_static:g}, {p.n_surfaces} surfaces, "
                f"friction radius {radius:g} m) is {e.capacity:.1f} N m; lower the pedal or raise mu_static, "
                f"the friction radius or clutch_force_max{NEEDS_RESET}") from e
        return EpisodeStart(rows, init, clutch_c, [s.name for s in shifts], [SHIFTS.index(s.name) for s in shifts])

    def _begin(self, idx: np.ndarray, scen: Sequence[Any], start: EpisodeStart,
               rngs: Sequence[np.random.Generator] | None) -> None:
        """The episode state of ``idx`` from their started driveline: every per-episode array,
        the info block's constants, the commands and the first observation."""
        (pedal, stall_rpm, overrev_rpm, engine_factor, noise, clutch_tau, clutch_rate,
         odd, even, old_clutch, new_clutch) = start.rows
        old_clutch = old_clutch.astype(np.int64)
        init, dl = start.init, self.driveline
        dl.set_clutch_actuators(idx, clutch_tau, clutch_rate)
        self._start_heat(idx, start.clutch_c)
        self._noise[idx] = noise
        self._any_noise = bool((self._noise > 0).any())
        self._engine_factor[idx] = engine_factor
        self._engine_scaled = bool((self._engine_factor != 1.0).any())
        for k, i in enumerate(idx.tolist()):
            self.scenarios[i] = scen[k]
        self.pedal[idx] = pedal
        self._stall[idx] = stall_rpm * RPM_TO_RAD_S
        self._overrev[idx] = overrev_rpm * RPM_TO_RAD_S
        self.old_clutch[idx] = old_clutch
        self._off_col[idx] = self.old_clutch[idx] - 1
        self.new_clutch[idx] = new_clutch
        self._off_src[idx] = 3 * idx + self._off_col[idx]
        self._phase_base[idx] = 3 * self.old_clutch[idx]
        row = _BLOCK_WIDTH * idx
        self._obs_src[idx] = row[:, None] + self._gather_src[self._off_col[idx]]
        self._obs_factor[idx] = self._gather_factor[self._off_col[idx]]
        self._on_disc_src[idx] = row + np.where(self.new_clutch[idx] == 1, _I["omega_cl1"], _I["omega_cl2"])
        self._off_force_src[idx] = row + np.where(self.old_clutch[idx] == 1, _I["F1"], _I["F2"])
        self.shift_index[idx] = start.shift_index
        self._gears[:, idx] = odd, even
        self._shift_names[idx] = start.names
        info = self._info
        info[idx, _I["pedal"]] = self.pedal[idx]
        self._set_ratios(idx)
        self._cmd_force[idx] = self._init_force[idx] = init["force"]
        self._cmd_throttle[idx] = self._init_throttle[idx] = init["throttle"]
        self._prev_work[idx] = 0.0
        if self.shield is not None:
            self._shield_reason[idx], self._shield_delta[idx], self._shield_count[idx] = 0, 0.0, 0
            self._shield_fresh[idx] = True
        self._peak[idx] = 0.0
        self._hold[idx] = 0
        self.duration[idx] = self.episode_limit
        info[idx, _N_SIG:_REWARD_SLICE.stop] = 0.0
        info[idx, :_N_SIG] = dl.signals[idx]
        info[idx, _I["F1"]:_I["throttle"] + 1] = np.concatenate((dl.force[idx], dl.throttle[idx, None]), axis=1)
        info[idx, _I["lock"]] = dl.lock[idx]
        info[idx, _I["phase"]] = _PHASE[self.old_clutch[idx], dl.lock[idx]]
        self._update_friction(idx)
        self._potential[idx] = self._progress_potential(idx)
        self._observe(idx, rngs)
        self._prev_obs[idx] = self._obs[idx]
        self._started[idx] = True
        self._all_started = bool(self._started.all())

    def _set_ratios(self, idx: np.ndarray) -> None:
        """The info block's ``ratio_old``, ``ratio_new`` and ``direction`` of episodes ``idx``."""
        r, info = self.driveline.ratios[idx], self._info
        old = np.where(self.old_clutch[idx] == 1, r[:, 0], r[:, 1])
        new = np.where(self.old_clutch[idx] == 1, r[:, 1], r[:, 0])
        info[idx, _I["ratio_old"]] = old
        info[idx, _I["ratio_new"]] = new
        info[idx, _I["direction"]] = np.where(new < old, 1.0, -1.0)

    def initial_action(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        """The action that holds the reset state (absolute mode; zeros in delta mode).

        The reset's commands, also after steps (not the last commanded ones).
        """
        if self.action_mode in ("delta", "shift"):
            return np.zeros((self._init_force[idx].shape[0], 3), dtype=np.float32)
        return action_from_commands(self._init_force[idx], self._init_throttle[idx], self.force_max)

    # ------------------------------------------------------------------- step
    def commands(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Validate the actions (N, 3) and map them to forces (N, 2) and throttle (N,)."""
        a = batch_action(action, self.num_envs)
        if self.action_mode == "absolute":
            # Clipping x to [0, 1] also clips the action to [-1, 1]; the throttle's scale is 1.
            x = a + 0.9
            x /= 1.9
            np.maximum(x, 0.0, out=x)
            np.minimum(x, 1.0, out=x)
            np.multiply(x, self._cmd_scale, out=self._cmd)
        elif self.action_mode == "delta":
            a = np.minimum(np.maximum(a, -1.0), 1.0)
            clip(self._cmd_force + a[:, :2] * DELTA_FORCE, 0.0, self.force_max, out=self._cmd_force)
            clip(self._cmd_throttle + a[:, 2] * DELTA_THROTTLE, 0.0, 1.0, out=self._cmd_throttle)
        else:
            self._shift_commands(a)
        return self._cmd_force, self._cmd_throttle

    def _shift_commands(self, a: np.ndarray) -> None:
        """``action_mode="shift"``: (off-going force rate, oncoming force rate, throttle
        intervention); see the module docstring, Action Space."""
        rate = np.minimum(np.maximum(a[:, :2], -1.0), 1.0) * SHIFT_FORCE_RATE
        # (off, on) -> (CL1, CL2): reversed where the off-going clutch is CL2
        rate = np.where(self._off_col[:, None] == 0, rate, rate[:, ::-1])
        clip(self._cmd_force + rate, 0.0, self.force_max, out=self._cmd_force)
        u = a[:, 2]
        band = 1.0 / (1.0 - SHIFT_NO_INTERVENTION)
        raise_ = np.minimum(np.maximum((u - SHIFT_NO_INTERVENTION) * band, 0.0), 1.0)
        cut = np.minimum(np.maximum((-u - SHIFT_NO_INTERVENTION) * band, 0.0), 1.0)
        change = raise_ * (1.0 - self.pedal) - cut * self.pedal + self.pedal - self._cmd_throttle
        limit = np.where(np.abs(u) <= SHIFT_NO_INTERVENTION, SHIFT_HAND_BACK_RATE, SHIFT_THROTTLE_RATE)
        self._cmd_throttle += np.minimum(np.maximum(change, -limit), limit)

    def step(self, action: np.ndarray, rngs: Sequence[np.random.Generator] | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance all sub-environments; returns (obs, reward, terminated, failed).

        ``failed`` marks terminations by stall, over-rev or time limit.
        """
        if not self._all_started:
            raise reset_needed(np.flatnonzero(~self._started).tolist())
        force, throttle = self.commands(action)
        if self.shield is not None:
            self._shield_step()
        dl = self.driveline
        dl.step_in_range(force, throttle)
        if self.thermal is not None:
            self._heat_step()
        w, col = self.reward_weights, self._col
        # The block's acceleration is still the last step's: the jerk needs no copy of it.
        fill = self._filled_from
        jerk2 = np.subtract(self._accel_after, self._accel_before)
        jerk2 *= 1.0 / CONTROL_DT
        np.concatenate((fill[0], jerk2, *fill[2:]), axis=1, out=self._filled)
        jerk = col["jerk"]
        abs_jerk = np.abs(jerk)
        if w.comfort_peak:
            excess_before = w.peak_excess(self._peak)
        if w.peak_jerk:
            whole_before = np.minimum(self._peak, w.peak_jerk_cap)
        np.maximum(self._peak, abs_jerk, out=self._peak)
        work = col["friction_work"]
        np.add(col["friction_work1"], col["friction_work2"], out=work)
        work_step = work - self._prev_work
        self._prev_work[:] = work
        steps = dl.steps
        col["time"][:] = dl.time
        _PHASE_FLAT.take(self._phase_base + dl.lock, out=col["phase"], mode="clip")

        ok = dl.lock == self.new_clutch
        off_throttle = throttle - self.pedal
        np.abs(off_throttle, out=off_throttle)
        ok &= off_throttle <= 0.02
        ok &= self._cmd_flat.take(self._off_src) < 0.01 * self.force_max
        self._hold += 1
        self._hold *= ok
        success = self._hold >= SUCCESS_HOLD_STEPS
        omega_e = col["omega_e"]
        failed = omega_e < self._stall
        failed |= omega_e > self._overrev
        failed |= steps >= self.step_limit
        np.greater(failed, success, out=failed)  # failed and not a success
        if np.count_nonzero(success):
            self.duration[success] = (steps[success] - SUCCESS_HOLD_STEPS + 1) * CONTROL_DT
        col["success"][:] = success

        reward_jerk = col["reward_jerk"]
        np.multiply(jerk, 1.0 / COMFORT_JERK, out=reward_jerk)
        np.square(reward_jerk, out=reward_jerk)
        np.minimum(reward_jerk, w.jerk_cap, out=reward_jerk)
        reward_jerk *= -w.jerk
        np.multiply(work_step, -w.friction_work * 1e-3, out=col["reward_work"])
        col["reward_time"][:] = -w.time
        np.multiply(abs_jerk > w.comfort_jerk, -w.comfort, out=col["reward_comfort"])
        if w.comfort_peak:
            col["reward_comfort"][:] -= w.comfort_peak * (w.peak_excess(self._peak) - excess_before)
        if w.peak_jerk:
            col["reward_comfort"][:] -= w.peak_jerk * (np.minimum(self._peak, w.peak_jerk_cap) - whole_before)
        np.subtract(success * w.success_bonus, failed * w.failure_penalty, out=col["reward_terminal"])
        if self.thermal is not None:
            self._temperature_reward(col["reward_temperature"])
        if self._friction_moves:
            self._update_friction(slice(None))
        if w.progress:
            potential = self._progress_potential(slice(None))
            np.subtract(w.progress_discount * potential, self._potential, out=col["reward_progress"])
            self._potential[:] = potential
        reward = np.add.reduce(self._rewards, axis=1)
        if w.shield:
            reward -= w.shield * self._shield_delta
        self._observe(slice(None), rngs)
        return self.observation(), reward, success | failed, failed

    # ---------------------------------------------------------------- shield
    def _begin_shield(self, value: Any) -> None:
        """The optional safety shield (``ddct_gym.shield``) on the nominal model."""
        self.shield = shield_argument(value)
        n = self.num_envs
        self._shield_reason = np.zeros(n, dtype=np.int64)
        self._shield_delta = np.zeros(n)
        self._shield_count = np.zeros(n, dtype=np.int64)  # steps the shield changed, this episode
        self._shield_prev_speeds = np.zeros((n, 3))  # rad/s: engine and disc speeds the last step started at
        self._shield_fresh = np.ones(n, dtype=bool)  # a shift's first step: no speed change measured yet
        if self.reward_weights.shield and self.shield is None:
            raise ValueError("reward_weights.shield charges the shield's projection distance: it needs shield=True")
        p = self.params
        self._shield_model = NominalModel(self._nominal_torque_per_newton, self.driveline.engine,
                                          p.inertia_engine + p.inertia_input, p.clutch_force_max)

    def _shield_step(self) -> None:
        """Project this step's commands onto the shield's invariants, in place, and count."""
        dl, col = self.driveline, self._col
        discs = self._discs
        speeds = np.concatenate((col["omega_e"][:, None], discs), axis=1)
        rate = np.where(self._shield_fresh[:, None], 0.0, (speeds - self._shield_prev_speeds) / CONTROL_DT)
        self._shield_prev_speeds[:] = speeds
        self._shield_fresh[:] = False
        seen = ShieldMeasured(col["omega_e"], discs, dl.force, dl.lock[:, None] == _CLUTCHES, self._stall,
                              self._overrev, self.new_clutch - 1,
                              None if self.estimate is None else self.estimate.interface_c, rate[:, 1:], rate[:, 0])
        force, throttle, self._shield_reason, self._shield_delta = shield_project(
            self.shield, self._shield_model, seen, self._cmd_force, self._cmd_throttle)
        self._cmd_force[:] = force
        self._cmd_throttle[:] = throttle
        self._shield_count += self._shield_reason != 0

    def _shield_info(self) -> list[np.ndarray]:
        """``SHIELD_KEYS`` of every sub-env, as arrays."""
        return [self._shield_reason != 0, self._shield_reason.copy(), self._shield_delta.copy(),
                self._shield_count.copy(), -self.reward_weights.shield * self._shield_delta]

    # ----------------------------------------------------------- clutch heat
    def _begin_heat(self, idx: np.ndarray, scen: Sequence[Any]) -> tuple[np.ndarray | None, Any]:
        """The start node temperatures (len(idx), 6) of episodes ``scen`` (None with the thermal
        network off): each clutch's ``clutch_temperature`` or, where a scenario carries them, its
        ``thermal_nodes``; and the fade they start with, as the driveline's ``friction_scale``."""
        self.friction.reset(idx, [s.params for s in scen])
        if self.thermal is None:
            return None, None
        p = self.thermal.params
        carried = [getattr(s, "thermal_nodes", None) for s in scen]
        if all(c is not None for c in carried):  # a drive's windows: every node carried in
            nodes = np.array(carried, dtype=float).reshape(-1, 6)
        else:
            clutch_c = np.array([s.clutch_temperature or (p.start_c, p.start_c) for s in scen], dtype=float)
            nodes = start_temperatures(p, clutch_c.reshape(-1, 2))
            for k, c in enumerate(carried):
                if c is not None:
                    nodes[k] = c
        interface = nodes[:, INTERFACE_COLUMNS]
        fade = self.friction.factors(idx, interface, np.zeros_like(interface))[1]
        return nodes, (fade, fade)

    def _start_heat(self, idx: np.ndarray, nodes_c: np.ndarray | None) -> None:
        """Start the thermal truth and the control unit's estimate of ``idx`` at ``nodes_c``."""
        if self.thermal is None:
            return
        self.thermal.reset_nodes(idx, nodes_c)
        self.estimate.reset_nodes(idx, nodes_c)
        self._thermal_work[idx] = self.driveline.friction_work[idx]
        interface = nodes_c[:, INTERFACE_COLUMNS]
        self._peak_temp[idx] = interface.max(axis=1)
        self._block[idx, _TEMPS] = interface / ob.TEMPERATURE_SCALE_C

    def _heat_step(self) -> None:
        """The thermal truth takes the friction work the integrator added in the step (exactly);
        the control unit's estimate the work it computes from forces and measured slips."""
        dl = self.driveline
        work_now = dl.friction_work
        self.thermal.step(work_now - self._thermal_work)
        self._thermal_work[:] = work_now
        sig = dl.signals
        slip = sig[:, _I["omega_in"], None] - sig[:, _I["omega_cl1"]:_I["omega_cl2"] + 1]
        slip *= dl.lock[:, None] != _CLUTCHES  # a locked clutch does not slip
        self.estimate.step(estimated_work(self._nominal_torque_per_newton, dl.force, slip, CONTROL_DT))
        np.multiply(self.estimate.interface_c, 1.0 / ob.TEMPERATURE_SCALE_C, out=self._block[:, _TEMPS])

    def _temperature_reward(self, out: np.ndarray) -> None:
        """The temperature term: the rise of the episode's peak interface temperature's excess
        over the threshold, so that it sums to the weight times the excess of the peak."""
        w = self.reward_weights
        before = w.temperature_excess(self._peak_temp) if w.temperature else None
        np.maximum(self._peak_temp, self.thermal.interface_c.max(axis=1), out=self._peak_temp)
        if before is not None:
            np.multiply(w.temperature_excess(self._peak_temp) - before, -w.temperature, out=out)

    def _update_friction(self, idx: np.ndarray | slice) -> None:
        """The coefficients of the next step from the interface temperatures and the slips now,
        into the driveline and ``info`` (``mu_cl1``, ``mu_cl2``: the kinetic ones)."""
        mu = slice(_I["mu_cl1"], _I["mu_cl2"] + 1)
        if not self._friction_moves:
            self._info[idx, mu] = self.friction.mu_kinetic[idx]
            return
        temps = None if self.thermal is None else self.thermal.interface_c[idx]
        if isinstance(idx, slice) and not self._faded and not self.friction.slip_table[0] and \
                temps.max() <= self.friction.onset_c.min():
            return  # every clutch below every onset, and none faded since the last step: nothing moves
        info = self._info[idx]
        slip = info[:, _I["omega_in"], None] - info[:, _I["omega_cl1"]:_I["omega_cl2"] + 1]
        kinetic, static = self.friction.factors(idx, temps, slip)
        self.driveline.scale_friction(idx, kinetic, static)
        self._info[idx, mu] = self.friction.mu_kinetic[idx] * kinetic
        if isinstance(idx, slice):
            self._faded = bool((static < 1.0).any())
        else:
            self._faded = True  # a reset's rows: the next step looks at every sub-env again

    def _progress_potential(self, idx: np.ndarray | slice) -> np.ndarray:
        """The progress potential Phi (see the module docstring, Rewards): 0 exactly in the
        success state, lower the further the shift is from it."""
        info, flat = self._info[idx], self._block_flat
        slip = info[:, _I["omega_in"]] - flat.take(self._on_disc_src[idx])
        off_force = flat.take(self._off_force_src[idx]) / self.force_max
        hand_back = np.abs(info[:, _I["throttle"]] - self.pedal[idx]) + off_force
        hand_back *= PROGRESS_HAND_BACK
        np.copyto(hand_back, PROGRESS_LOCK, where=info[:, _I["lock"]] != self.new_clutch[idx])
        distance = np.abs(slip) / SLIP_SCALE + hand_back
        return distance * -self.reward_weights.progress

    # ----------------------------------------------------------- observation
    def _observe(self, idx: np.ndarray | slice, rngs: Sequence[np.random.Generator] | None) -> None:
        # The derived columns of every sub-env (as cheap as those of a few), then one gather.
        # The slips are one rounded difference each (a product's two-term sum would round with
        # the batch size in some BLAS kernels, and a locked clutch's slip must be 0).
        slips = self._block[:, _SLIPS]
        np.subtract(self._omega_in, self._discs, out=slips)
        slips *= 1.0 / SLIP_SCALE
        if self.framed:
            np.equal(self._lock_col, _CLUTCHES, out=self._block[:, _LOCKED])
        scaled = self._block_flat.take(self._obs_src[idx])
        scaled *= self._obs_factor[idx]
        if self._engine_scaled:
            # the control unit's engine torque estimate is the map's value, not the true torque
            scaled[:, ob.INDEX["T_e_est"]] /= self._engine_factor[self._rows[idx]]
        if rngs is not None and self._any_noise:
            std = self._noise[self._rows[idx]]
            noisy = std > 0
            if noisy.all():
                scaled[:, ob.MEASURED] += std[:, None] * _normals(rngs, range(std.size))
            elif noisy.any():
                on = np.flatnonzero(noisy)
                scaled[np.ix_(on, ob.MEASURED)] += std[on, None] * _normals(rngs, on.tolist())
        if self.obs_delay:
            self._prev_obs[idx] = self._obs[idx]
        if isinstance(idx, slice):
            clip(scaled, self._obs_low, self._obs_high, out=self._obs[idx])
        else:
            self._obs[idx] = clip(scaled, self._obs_low, self._obs_high, out=scaled)

    def observation(self) -> np.ndarray:
        """The observations (N, 18) of the last step (or the delayed ones), a copy."""
        return (self._prev_obs if self.obs_delay else self._obs).copy()

    def observation_rows(self, idx: np.ndarray) -> np.ndarray:
        return (self._prev_obs if self.obs_delay else self._obs)[idx]

    # ------------------------------------------------------------------ info
    def info_arrays(self, ended: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Batched info dict (fresh, contiguous arrays), with Gymnasium's ``_key`` masks.

        The masks are one shared read-only all-True array (every sub-env has every key).
        """
        out: dict[str, np.ndarray] = dict(zip(INFO_KEYS, self._info.T.copy(), strict=True))
        for name in _INT_KEYS:
            out[name] = out[name].astype(np.int64)
        for name in _BOOL_KEYS:
            out[name] = out[name].astype(bool)
        out["gear_odd"], out["gear_even"] = self._gears[0].copy(), self._gears[1].copy()
        out["shift"] = self._shift_names.copy()
        if self.thermal is not None:
            out.update(zip(THERMAL_KEYS, self._thermal_info().T, strict=True))
        if self.shield is not None:
            out.update(zip(SHIELD_KEYS, self._shield_info(), strict=True))
        out.update(self._masks)
        if ended is not None and ended.any():
            out["shift_duration"], out["_shift_duration"] = self.duration.copy(), ended.copy()
        return out

    def _thermal_info(self) -> np.ndarray:
        """``THERMAL_KEYS`` of every sub-env (N, 4): interface temperatures (C), heat stored and
        heat lost since reset (J)."""
        th = self.thermal
        return np.column_stack((th.interface_c, th.heat_stored, th.heat_lost))

    def info_row(self, i: int, ended: bool) -> dict[str, Any]:
        """Info of sub-environment ``i`` as Python scalars (the single env's info)."""
        out: dict[str, Any] = dict(zip(INFO_KEYS, self._info[i].tolist(), strict=False))
        out["lock"], out["phase"], out["success"] = int(out["lock"]), int(out["phase"]), bool(out["success"])
        dl = self.driveline
        out["gear_odd"], out["gear_even"] = int(dl.odd_gear[i]), int(dl.even_gear[i])
        out["shift"] = self._shift_names[i]
        if self.thermal is not None:
            out.update(zip(THERMAL_KEYS, self.thermal.summary(i), strict=True))
        if self.shield is not None:
            out.update(zip(SHIELD_KEYS, (v[i].item() for v in self._shield_info()), strict=True))
        if ended:
            out["shift_duration"] = float(self.duration[i])
        return out


OBSERVATION_SPACE = gym.spaces.Box(ob.LOW, ob.HIGH, (ob.SIZE,), np.float32)
SHIFT_OBSERVATION_SPACE = gym.spaces.Box(ob.SHIFT_LOW, ob.SHIFT_HIGH, (ob.SHIFT_SIZE,), np.float32)
ACTION_SPACE = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)


NEEDS_RESET = " (this sub-env needs a new reset)"
MAX_REDRAWS = 100  # draws of an autoreset before an impossible start is raised after all


def _corner_randomizations(rnd: Randomization | None) -> list[Randomization | None]:
    """Degenerate randomizations at the corners that load the old clutch most at the start:
    the lowest friction and friction radius and the strongest engine, mass and grade at both
    ends (``tests/test_env_input_checks.py`` checks the shipped ranges the same way)."""
    if rnd is None:
        return [None]

    def end(r: tuple[float, float] | None, which: int) -> tuple[float, float] | None:
        return None if r is None else (r[which], r[which])

    loading = {"mu_kinetic": end(rnd.mu_kinetic, 0), "mu_static_ratio": end(rnd.mu_static_ratio, 0),
               "friction_radius": end(rnd.friction_radius, 0), "engine_torque": end(rnd.engine_torque, 1)}
    return [dataclasses.replace(rnd, mass=mass, grade=grade, **loading)
            for mass in dict.fromkeys((end(rnd.mass, 0), end(rnd.mass, 1)))
            for grade in dict.fromkeys((end(rnd.grade, 0), end(rnd.grade, 1)))]


def start_corners(distribution: ScenarioDistribution, params: DDCTParams,
                  options: Sequence[Mapping[str, Any] | None]) -> list[Scenario]:
    """The scenarios at the corners of ``distribution`` under each of the reset ``options``:
    every shift and the pedal range's ends (and 0 with power-off draws) the options leave open,
    at both ends of the speed spread, at each of ``_corner_randomizations``."""
    rng = np.random.default_rng(0)
    lo, hi = distribution.pedal_range
    open_pedals = tuple(dict.fromkeys((lo, hi, *((0.0,) if distribution.power_off_share else ()))))
    scenarios = []
    for opts in {repr(o): dict(o or {}) for o in options}.values():
        shifts = (opts.pop("shift"),) if "shift" in opts else distribution.shifts
        pedals = (opts.pop("pedal"),) if "pedal" in opts else open_pedals
        for rnd in _corner_randomizations(distribution.randomization):
            for shift in shifts:
                for pedal in pedals:
                    corner = ScenarioDistribution((shift,), (pedal, pedal), rnd)
                    spread = distribution.speed_spread if "speed_kmh" not in opts else 0.0
                    for u in dict.fromkeys((0.0, 1.0) if spread else (0.5,)):
                        speed = {} if not spread else {"speed_kmh": distribution.speed_kmh(shift, pedal, u)}
                        scenarios.append(corner.draw(rng, params, {**opts, **speed}))
    return scenarios


def observation_space(action_mode: str, thermal: bool = False) -> gym.spaces.Box:
    """The observation space that goes with an action mode (the shift frame for ``"shift"``),
    with the temperature estimates at its end when the thermal network is on."""
    if not thermal:
        return SHIFT_OBSERVATION_SPACE if action_mode == "shift" else OBSERVATION_SPACE
    _, _, low, high = ob.layout(action_mode == "shift", True)
    return gym.spaces.Box(low, high, (low.size,), np.float32)


def per_env_options(options: dict[str, Any], n: int) -> list[dict[str, Any] | None]:
    """A vector reset's options, one dict (or None) per sub-env: ``options["scenarios"]`` (a list
    of ``n``) or the same options for all; the dict is the reset's own (``scenarios`` is popped)."""
    scenarios = options.pop("scenarios", None)
    if scenarios is None:
        return [options or None] * n
    if options:
        raise ValueError(f"pass either 'scenarios' or one scenario's keys, not both: {sorted(options)}")
    if len(scenarios) != n:
        raise ValueError(f"options['scenarios'] must hold {n} dicts (one per sub-env), got {len(scenarios)}")
    return [dict(s) if s is not None else None for s in scenarios]


def final_step(obs: np.ndarray, info: dict[str, Any], ended: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """``final_obs`` and ``final_info`` of a ``SAME_STEP`` autoreset: the ended sub-envs' last
    observations (None elsewhere) and the step's info with every key masked by ``ended``."""
    final_obs = np.full(ended.size, None, dtype=object)
    for i in np.flatnonzero(ended).tolist():
        final_obs[i] = obs[i].copy()
    final_info = {k: v for k, v in info.items() if not k.startswith("_")}
    for k in list(final_info):
        final_info[f"_{k}"] = ended
    return final_obs, final_info


class DDCTShiftEnv(gym.Env):
    """Single DDCTShift-v0 environment (the batch of one of ``ShiftCore``); see the module docstring."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}
    core_class: ClassVar[type] = ShiftCore

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        if "replay_hard" in kwargs:
            raise ValueError("replay_hard is an option of the vector env, whose autoresets it steers; "
                             "the single env starts only the scenarios its reset is given or draws")
        self.core = self.core_class(1, **kwargs)
        self.params = self.core.params
        self.render_mode = render_mode
        self.observation_space = observation_space(self.core.action_mode, self.core.thermal is not None)
        self.action_space = ACTION_SPACE
        self._index = np.zeros(1, dtype=np.int64)
        self._trace: list[dict[str, Any]] = []
        self._ended = False  # the episode terminated: step needs a reset first

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.core.reset(self._index, [self.np_random], [options])
        self._ended = False
        info = self.core.info_row(0, False)
        self._trace = [info] if self.render_mode else []
        return self.core.observation()[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ended:
            raise ResetNeededError("the episode has terminated: call reset() before step() (stepping on would simulate "
                              "past the shift's end and pay its terminal reward again)")
        a = single_action(action)
        obs, reward, terminated, _ = self.core.step(a[None], [self.np_random])
        done = self._ended = bool(terminated[0])
        info = self.core.info_row(0, done)
        if self.render_mode:
            self._trace.append(info)
        return obs[0], float(reward[0]), done, False, info

    def initial_action(self) -> np.ndarray:
        """The action that holds the state reached by ``reset``."""
        return self.core.initial_action()[0]

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from ddct_gym.rendering import render_rgb

        return render_rgb(self._trace)


class DDCTShiftVectorEnv(VectorEnv):
    """Native batched DDCTShift-v0: N sub-environments on one ``ShiftCore``.

    Autoreset ``SAME_STEP``: a sub-environment that ends is reset within the same ``step``;
    its last observation and info are in ``info["final_obs"]`` / ``info["final_info"]``,
    and its top-level info is already the new episode's reset info.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}
    core_class: ClassVar[type] = ShiftCore

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, max_episode_steps: int | None = None,
                 replay_hard: float = 0.0, **kwargs: Any) -> None:
        num_envs = _integer(num_envs, "num_envs", 1)
        self.replay = HardShiftReplay(replay_hard)
        if max_episode_steps is not None:
            max_episode_steps = _integer(max_episode_steps, "max_episode_steps (or None)", 1)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.num_envs = int(num_envs)
        self.core = self.core_class(self.num_envs, **kwargs)
        self.params = self.core.params
        self.render_mode = render_mode
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.single_observation_space = observation_space(self.core.action_mode, self.core.thermal is not None)
        self.single_action_space = ACTION_SPACE
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(ACTION_SPACE, self.num_envs)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._all = np.arange(self.num_envs)
        self._options: list[Mapping[str, Any] | None] = [None] * self.num_envs
        self._possible: set[str] = set()  # (distribution, reset options) pairs set_distribution checked
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._replays = np.zeros(self.num_envs, dtype=np.int64)  # times each sub-env's shift was replayed
        self.impossible_redraws = 0  # autoresets drawn again because the clutches could not start them
        self._trace: list[dict[str, Any]] = []

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        idx = self._all if mask is None else np.flatnonzero(np.asarray(mask, dtype=bool))
        if mask is not None and np.shape(mask) != (n,):
            raise ValueError(f"reset_mask must have shape ({n},)")
        if seed is not None:
            seeds = _seed_list(seed, n)
            for i in idx.tolist():
                self.rngs[i] = seeding.np_random(seeds[i])[0]
            self.replay.reseed(seeds[0])
        per_env = per_env_options(options, n)
        self.core.reset(idx, [self.rngs[i] for i in idx.tolist()], [per_env[i] for i in idx.tolist()])
        # only options that reset accepted are reused by autoreset
        for i in idx.tolist():
            self._options[i] = per_env[i]
        self._steps[idx] = 0
        self._replays[idx] = 0
        self._trace = [self.core.info_row(0, False)] if self.render_mode else []
        return self.core.observation(), self.core.info_arrays()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        core = self.core
        obs, reward, terminated, _ = core.step(actions, self.rngs)
        self._steps += 1
        truncated = (self._steps >= self.max_episode_steps) & ~terminated if self.max_episode_steps else \
            np.zeros(self.num_envs, dtype=bool)
        ended = terminated | truncated
        info = core.info_arrays(ended)
        if self.render_mode:
            self._trace.append(core.info_row(0, bool(ended[0])))
        if ended.any():
            idx = np.flatnonzero(ended)
            final_obs, final_info = final_step(obs, info, ended)
            # Autoreset: each ended sub-env starts its next scenario from its own generator,
            # drawn like its first one (the options of the last reset apply again), or a hard
            # shift from the replay pool.
            given = None
            if self.replay.share:
                rough = final_info["peak_jerk"] > core.reward_weights.comfort_jerk
                hard = np.flatnonzero(terminated & (~final_info["success"] | rough)).tolist()
                self.replay.add([core.scenarios[i] for i in hard], self._replays[hard].tolist())
                taken = self.replay.take(len(idx))
                given = [None if t is None else t[0] for t in taken]
                self._replays[idx] = [0 if t is None else t[1] + 1 for t in taken]
            self._autoreset(idx, given)
            self._steps[idx] = 0
            obs[idx] = core.observation_rows(idx)
            info = core.info_arrays()
            info.update(final_obs=final_obs, _final_obs=ended, final_info=final_info, _final_info=ended)
            if self.render_mode and ended[0]:
                self._trace = [core.info_row(0, False)]
        return obs, reward, terminated, truncated, info

    def _autoreset(self, idx: np.ndarray, given: list[Scenario | None] | None) -> None:
        """Start the next scenarios of sub-envs ``idx``; a draw the clutches cannot start is drawn
        again (counted in ``impossible_redraws``, with a warning) rather than raised mid-run."""
        for attempt in range(MAX_REDRAWS + 1):
            try:
                self.core.reset(idx, [self.rngs[i] for i in idx.tolist()], [self._options[i] for i in idx.tolist()],
                                given)
                return
            except ValueError as e:
                if not isinstance(e.__cause__, StartError) or attempt == MAX_REDRAWS:
                    raise
                self.impossible_redraws += 1
                warnings.warn(f"autoreset drew an impossible start and draws again ({self.impossible_redraws} so "
                              f"far): {str(e).removesuffix(NEEDS_RESET)}", RuntimeWarning, stacklevel=3)

    def render(self) -> np.ndarray | None:
        """The shift so far of sub-environment 0."""
        if self.render_mode != "rgb_array":
            return None
        from ddct_gym.rendering import render_rgb

        return render_rgb(self._trace)

    @property
    def distribution(self) -> ScenarioDistribution:
        """The scenario distribution later (auto)resets draw from (``set_distribution`` changes it)."""
        return self.core.distribution

    def initial_action(self) -> np.ndarray:
        """Actions (N, 3) that hold the states reached by the last reset of each sub-env."""
        return self.core.initial_action()

    def set_distribution(self, shifts: Sequence[str] | None = None, pedal_range: tuple[float, float] | None = None,
                         randomize: bool | str | Randomization | Mapping[str, Any] | None = None,
                         power_off_share: float | None = None, speed_spread: float | None = None) -> None:
        """Change the scenario distribution of later (auto)resets; for curricula. A distribution
        whose corners cannot start under the sub-envs' reset options is refused (``ValueError``)
        and the old one kept: an autoreset would meet the impossible start mid-run."""
        old = self.core.distribution
        self.core.set_distribution(shifts, pedal_range, randomize, power_off_share, speed_spread)
        # A curriculum or the plan bandit switches between a few distributions many times: each
        # pair of distribution and reset options is checked once.
        key = repr((self.core.distribution, list({repr(o): None for o in self._options})))
        if key in self._possible:
            return
        corners = start_corners(self.core.distribution, self.core.params, self._options)
        if not corners:
            self._possible.add(key)
            return
        scratch = ShiftCore(len(corners), params=self.core.params, actuators=self.core.actuators)
        rng = np.random.default_rng(0)
        try:
            scratch.reset(np.arange(len(corners)), [rng] * len(corners), [None] * len(corners), given=corners)
        except ValueError as e:
            self.core.distribution = old
            given = list({repr(o): o for o in self._options}.values())
            raise ValueError(f"set_distribution: the new distribution reaches a start that is impossible under the "
                             f"reset options {given}: {str(e).removesuffix(NEEDS_RESET)}; narrow the "
                             "randomization or the pedal range, or reset with other options first") from None
        self._possible.add(key)

    def set_reward_weights(self, weights: RewardWeights) -> None:
        """Change the reward weights from the next step on; for curricula."""
        self.core.set_reward_weights(weights)
