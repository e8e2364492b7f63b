"""Shift scenarios: shift names, the shift schedule, scenario draws and randomization.

A scenario is the shift (``"1-2"`` ... ``"5-6"`` up, ``"2-1"`` ... ``"6-5"`` down), the vehicle
speed at the shift command (km/h), the driver's pedal (0..1; 0 is a power-off shift), the
road grade (rad), optional parameter overrides, and optionally the episode's clutch actuator
lag and rate limit, its sensor noise and its clutch start temperatures (docs/environment.md,
Scenarios). ``Randomization``
holds the domain randomization ranges (its docstring gives each factor's range and reason).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddct_gym.driveline import ActuatorConfig
from ddct_gym.params import FADE_DEPTH_MAX, FADE_REFERENCE_C, DDCTParams, real_number, with_overrides
from ddct_gym.thermal import check_temperature

UPSHIFTS = ("1-2", "2-3", "3-4", "4-5", "5-6")
DOWNSHIFTS = ("2-1", "3-2", "4-3", "5-4", "6-5")
SHIFTS = UPSHIFTS + DOWNSHIFTS

# Shift schedule (paper Fig. 6), km/h = offset + slope * pedal, indexed by the lower gear.
_UPSHIFT_LINES = ((11.5, 20.0), (20.0, 35.0), (30.0, 45.0), (40.0, 55.0), (50.0, 60.0))
_DOWNSHIFT_LINES = ((5.0, 7.0), (14.0, 25.0), (22.0, 35.0), (30.0, 45.0), (40.0, 50.0))

SCENARIO_KEYS = ("shift", "speed_kmh", "pedal", "grade", "params", "actuators", "obs_noise", "clutch_temperature")


@dataclass(frozen=True)
class Shift:
    """A shift between adjacent gears; odd gears run on CL1, even gears on CL2."""

    name: str
    old_gear: int
    new_gear: int

    @property
    def upshift(self) -> bool:
        return self.new_gear > self.old_gear

    @property
    def odd_gear(self) -> int:
        return self.old_gear if self.old_gear % 2 else self.new_gear

    @property
    def even_gear(self) -> int:
        return self.new_gear if self.old_gear % 2 else self.old_gear

    @property
    def old_clutch(self) -> int:
        """1 (CL1, odd gears) or 2 (CL2, even gears)."""
        return 1 if self.old_gear % 2 else 2

    @property
    def new_clutch(self) -> int:
        return 3 - self.old_clutch


def parse_shift(name: str) -> Shift:
    """``"1-2"`` -> Shift; unknown names raise ``ValueError``."""
    shift = _SHIFT_BY_NAME.get(name) if isinstance(name, str) else None
    if shift is None:
        raise ValueError(f"unknown shift {name!r}; known shifts: {', '.join(SHIFTS)}")
    return shift


# Every autoreset parses its shift's name several times: one frozen Shift per name, made once.
_SHIFT_BY_NAME = {name: Shift(name, *(int(g) for g in name.split("-"))) for name in SHIFTS}


def schedule_speed_kmh(shift: str, pedal: float) -> float:
    """Vehicle speed (km/h) at which the shift schedule commands ``shift`` at ``pedal``."""
    s = parse_shift(shift)
    lower = min(s.old_gear, s.new_gear)
    offset, slope = (_UPSHIFT_LINES if s.upshift else _DOWNSHIFT_LINES)[lower - 1]
    return offset + slope * float(pedal)


Range = tuple[float, float]
MAX_SPEED_SPREAD = 0.5  # ScenarioDistribution.speed_spread: at most +-50 % around the schedule

# The factors of ``Randomization``: the first three are drawn from the scenario's own five
# uniform numbers (shift, pedal, mass, mu, grade); the others from seven more, drawn only
# when one of them is on, always all seven, in this order.
BASE_FACTORS = ("mass", "mu_kinetic", "grade")
EXTRA_FACTORS = ("mu_static_ratio", "friction_radius", "friction_radius", "engine_torque", "clutch_time_constant",
                 "clutch_rate_limit", "obs_noise")
# The friction fade's factors: two more numbers, drawn only when one of them is on, after the
# speed's; then, when the distribution draws start temperatures, one per clutch.
FADE_FACTORS = ("fade_onset", "fade_depth")
_N_BASE_DRAWS = 5
_N_EXTRA_DRAWS = len(EXTRA_FACTORS)
# lowest allowed value (inclusive or not) of each range
_RANGE_FLOOR = {"mass": (0.0, False), "mu_kinetic": (0.0, False), "grade": (-0.5, False),
                "mu_static_ratio": (1.0, True), "friction_radius": (0.0, False), "engine_torque": (0.0, False),
                "clutch_time_constant": (0.0, True), "clutch_rate_limit": (0.0, False), "obs_noise": (0.0, True),
                "fade_onset": (0.0, False), "fade_depth": (0.0, True)}


def temperature_range(value: Any) -> tuple[float, float] | None:
    """A start temperature range (low, high), C, checked (within the thermal network's reset range), or None."""
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"clutch_temperature_range must be a (low, high) pair in C or None, got {value!r}")
    lo, hi = (check_temperature(v, "clutch_temperature_range") for v in value)
    if not lo <= hi:
        raise ValueError(f"clutch_temperature_range must be (low, high) with low <= high, got {value!r}")
    return (lo, hi)


@dataclass(frozen=True)
class Randomization:
    """Domain randomization: a range (low, high) per factor, drawn uniformly per episode, or
    None for off. The default is the mass, friction and grade randomization of the shipped
    ``robust`` suite with static friction above kinetic; ``Randomization.wide()`` (``WIDE``)
    turns every factor on.

    Each factor: default range / ``wide()`` range, what it sets, and why it varies.

    - ``mass``: 0.85..1.15 / the same, a factor on ``vehicle_mass``: load and passengers.
    - ``mu_kinetic``: 0.8..1.2 / the same, a factor on ``mu_kinetic`` (and on ``mu_static``
      too while ``mu_static_ratio`` is off): facing temperature, wear and bedding-in.
    - ``grade``: -0.05..0.08 / the same, the road grade in rad (set, not scaled): the road.
    - ``mu_static_ratio``: 1.0..1.25 / 1.0..1.3, ``mu_static = ratio x mu_kinetic``: dry
      facings stick above their sliding friction (the model needs ``mu_static >= mu_kinetic``);
      ``Randomization(mu_static_ratio=None)`` scales both together, as the shipped ``robust``
      suite was drawn.
    - ``friction_radius``: off / 0.95..1.05, a factor on ``friction_radius_cl1`` and one on
      ``friction_radius_cl2``, drawn independently: wear moves each facing's contact band.
    - ``engine_torque``: off / 0.9..1.1, ``engine_torque_factor`` (true engine torque over the
      map's): fuel quality, intake air temperature, engine ageing. The control unit's estimate
      ``T_e_est`` in the observation stays the map's value: it does not see the error.
    - ``clutch_time_constant``: off / 0.005..0.03 s, first-order lag of both clutch forces:
      the position loop of an electromechanical clutch actuator.
    - ``clutch_rate_limit``: off / 3e4..1.2e5 N/s, slope limit of both clutch forces: the
      actuator motor's top speed (a full 6000 N clamp takes 50..200 ms).
    - ``obs_noise``: off / 0..0.002, std of the Gaussian sensor noise on the measured entries
      (observation units; 0.002 is 1.5 rad/s or 14 rpm on the speeds, 0.6 rad/s on the slips,
      0.08 m/s on the vehicle speed, 0.01 m/s^2 on the acceleration): the resolution and
      electrical noise of the speed sensors.
    - ``fade_onset``: off / off, ``fade_onset_c`` (C, set): where the friction starts to fade
      with the interface temperature (with the thermal network on); 220..280 C spans the
      250-300 C at which phenolic resins decompose, less a margin for facings that go early.
    - ``fade_depth``: off / off, ``fade_depth`` (set): the coefficient's loss at 350 C, 0.2..0.4
      across organic facings. Neither is in ``wide()``, so that its draws stay as they were.

    The drawn values replace the env's own actuator lag and rate limit and its ``obs_noise``
    for that episode (the engine lag stays the env's); values a reset's options give are
    never drawn over. Ranges are checked: low <= high, finite, and factors and the rate limit
    > 0, the ratio >= 1, time constant and noise >= 0, grade within (-0.5, 0.5) rad.
    """

    mass: Range | None = (0.85, 1.15)
    mu_kinetic: Range | None = (0.8, 1.2)
    grade: Range | None = (-0.05, 0.08)
    mu_static_ratio: Range | None = (1.0, 1.25)
    friction_radius: Range | None = None
    engine_torque: Range | None = None
    clutch_time_constant: Range | None = None
    clutch_rate_limit: Range | None = None
    obs_noise: Range | None = None
    fade_onset: Range | None = None
    fade_depth: Range | None = None

    def __post_init__(self) -> None:
        for name, (floor, inclusive) in _RANGE_FLOOR.items():
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
                raise ValueError(f"Randomization.{name} must be a (low, high) pair or None, got {value!r}")
            lo, hi = (real_number(v, f"Randomization.{name}") for v in value)
            if not lo <= hi:
                raise ValueError(f"Randomization.{name} must be (low, high) with low <= high, got {value!r}")
            if lo < floor or (lo == floor and not inclusive):
                raise ValueError(f"Randomization.{name} must be {'>=' if inclusive else '>'} {floor:g}, got {value!r}")
            if name == "grade" and not hi < 0.5:
                raise ValueError(f"Randomization.grade must lie in (-0.5, 0.5) rad, got {value!r}")
            if name == "fade_onset" and not hi < FADE_REFERENCE_C:
                raise ValueError(f"Randomization.fade_onset must lie below {FADE_REFERENCE_C:g} C, got {value!r}")
            if name == "fade_depth" and not hi <= FADE_DEPTH_MAX:
                raise ValueError(f"Randomization.fade_depth must lie in [0, {FADE_DEPTH_MAX:g}], got {value!r}")
            object.__setattr__(self, name, (lo, hi))

    @classmethod
    def wide(cls) -> Randomization:
        """Every factor on (see the class docstring for the ranges and their reasons)."""
        return cls(mu_static_ratio=(1.0, 1.3), friction_radius=(0.95, 1.05), engine_torque=(0.9, 1.1),
                   clutch_time_constant=(0.005, 0.03), clutch_rate_limit=(3.0e4, 1.2e5), obs_noise=(0.0, 0.002))

    @property
    def extended(self) -> bool:
        """True when a factor beyond mass, friction and grade is on (seven more draws per episode)."""
        return any(getattr(self, name) is not None for name in EXTRA_FACTORS)

    @property
    def fades(self) -> bool:
        """True when the friction fade is randomized (two more draws per episode)."""
        return self.fade_onset is not None or self.fade_depth is not None

    def fade_factors(self, u: Sequence[float] | None) -> dict[str, float]:
        """``fade_onset_c`` and ``fade_depth`` of the factors that are on, from two uniform
        numbers (None when not ``fades``)."""
        if u is None:
            return {}
        return {key: _between(getattr(self, name), x) for name, key, x in
                zip(FADE_FACTORS, ("fade_onset_c", "fade_depth"), u, strict=True) if getattr(self, name) is not None}

    def factors(self, base: Sequence[float], extra: Sequence[float] | None) -> dict[str, float]:
        """The drawn values of the factors that are on, from uniform numbers in [0, 1): ``base``
        for mass, mu_kinetic, grade; ``extra`` (seven, or None when not ``extended``) for the
        rest, the friction radius once per clutch (keys ``friction_radius_cl1``, ``_cl2``)."""
        out: dict[str, float] = {}
        for name, u in zip(BASE_FACTORS, base, strict=True):
            if getattr(self, name) is not None:
                out[name] = _between(getattr(self, name), u)
        if extra is not None:
            keys = ("mu_static_ratio", "friction_radius_cl1", "friction_radius_cl2", "engine_torque",
                    "clutch_time_constant", "clutch_rate_limit", "obs_noise")
            for name, key, u in zip(EXTRA_FACTORS, keys, extra, strict=True):
                if getattr(self, name) is not None:
                    out[key] = _between(getattr(self, name), u)
        return out


WIDE = Randomization.wide()


def randomized_options(rnd: Randomization, rng: np.random.Generator, nominal: DDCTParams) -> dict[str, Any]:
    """One draw of ``rnd`` from ``rng``, written out as reset options (``grade``, ``params``,
    ``actuators``, ``obs_noise``) for fixed suites: three uniform numbers (mass, mu_kinetic,
    grade), then seven more when ``rnd.extended``. Values are rounded (mass to 1 g, friction
    and radii to 1e-6, grade to 1e-6 rad, rate limit to 1 N/s, time constant and noise to
    1e-6); ``mu_static`` is rounded from the rounded ``mu_kinetic`` times the ratio, so it
    stays >= ``mu_kinetic``."""
    base = rng.random(3)
    f = rnd.factors(base, rng.random(_N_EXTRA_DRAWS) if rnd.extended else None)
    out: dict[str, Any] = {}
    if "grade" in f:
        out["grade"] = round(f["grade"], 6)
    params: dict[str, float] = {}
    if "mass" in f:
        params["vehicle_mass"] = round(nominal.vehicle_mass * f["mass"], 3)
    if "mu_kinetic" in f:
        params["mu_kinetic"] = round(nominal.mu_kinetic * f["mu_kinetic"], 6)
        if "mu_static_ratio" not in f:
            params["mu_static"] = round(nominal.mu_static * f["mu_kinetic"], 6)
    if "mu_static_ratio" in f:
        params["mu_static"] = round(params.get("mu_kinetic", nominal.mu_kinetic) * f["mu_static_ratio"], 6)
    for k in (1, 2):
        if f"friction_radius_cl{k}" in f:
            params[f"friction_radius_cl{k}"] = round(getattr(nominal, f"friction_radius_cl{k}")
                                                     * f[f"friction_radius_cl{k}"], 6)
    if "engine_torque" in f:
        params["engine_torque_factor"] = round(nominal.engine_torque_factor * f["engine_torque"], 6)
    if params:
        out["params"] = params
    actuators: dict[str, float] = {}
    if "clutch_time_constant" in f:
        actuators["clutch_time_constant"] = round(f["clutch_time_constant"], 6)
    if "clutch_rate_limit" in f:
        actuators["clutch_rate_limit"] = round(f["clutch_rate_limit"], 0)
    if actuators:
        out["actuators"] = actuators
    if "obs_noise" in f:
        out["obs_noise"] = round(f["obs_noise"], 6)
    fade = rnd.fade_factors(rng.random(len(FADE_FACTORS)) if rnd.fades else None)
    if fade:
        out.setdefault("params", {}).update({k: round(v, 6) for k, v in fade.items()})
    return out


@dataclass(frozen=True)
class Scenario:
    """One fully specified shift episode. ``actuators`` holds the clutch actuator settings of
    this episode (``clutch_time_constant``, ``clutch_rate_limit``) where they differ from the
    env's, ``obs_noise`` the sensor noise std where it differs (None: the env's),
    ``clutch_temperature`` each clutch's start temperature (C) where given (None: the thermal
    network's default, ``ddct_gym.thermal.ThermalParams.start_c``)."""

    shift: str
    speed_kmh: float
    pedal: float
    grade: float
    params: DDCTParams = field(repr=False)
    actuators: Mapping[str, float | None] = field(default_factory=dict, hash=False)
    obs_noise: float | None = None
    clutch_temperature: tuple[float, float] | None = None

    @property
    def speed(self) -> float:
        """Vehicle speed at the shift command, m/s."""
        return self.speed_kmh / 3.6


@dataclass(frozen=True)
class ScenarioDistribution:
    """Which scenarios ``reset`` draws when its options leave parts unspecified.

    ``shifts``: the shift names to draw from (uniformly); ``pedal_range``: uniform pedal;
    ``randomization``: domain randomization ranges, or None (off, the default);
    ``power_off_share``: the share of draws whose pedal is 0 exactly, a power-off shift (the
    driver's foot off the pedal), the rest uniform in ``pedal_range``. A uniform pedal almost
    never draws a released one, yet drivers lift off for most coasting downshifts, and at pedal
    0 a low-speed downshift races the engine's stall. ``speed_spread``: the vehicle speed at
    the shift command is the schedule's times a factor uniform in [1 - spread, 1 + spread]
    (0, the default: the schedule's speed). A driver meets the schedule's line while
    accelerating or braking, and a control unit's schedule moves with load and hysteresis, so
    real shifts scatter around the line. ``clutch_temperature_range``: each clutch's start
    temperature uniform in it (C), drawn per clutch (None, the default: the thermal network's
    ``start_c``): a shift right after a hot launch, or a cold morning.
    """

    shifts: tuple[str, ...] = SHIFTS
    pedal_range: tuple[float, float] = (0.0, 1.0)
    randomization: Randomization | None = None
    power_off_share: float = 0.0
    speed_spread: float = 0.0
    clutch_temperature_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.shifts, str) or not hasattr(self.shifts, "__iter__"):
            raise ValueError(f"shifts must be a sequence of shift names, got {self.shifts!r}")
        object.__setattr__(self, "shifts", tuple(self.shifts))
        if not self.shifts:
            raise ValueError("ScenarioDistribution.shifts must not be empty")
        for s in self.shifts:
            if not isinstance(s, str):
                raise ValueError(f"shifts must hold shift names (str), got {s!r}")
            parse_shift(s)
        pr = self.pedal_range
        if isinstance(pr, (str, bytes)) or not hasattr(pr, "__len__") or len(pr) != 2:
            raise ValueError(f"pedal_range must be a (low, high) pair, got {pr!r}")
        lo, hi = (real_number(v, "pedal_range") for v in pr)
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"pedal_range must satisfy 0 <= low <= high <= 1, got {self.pedal_range}")
        object.__setattr__(self, "pedal_range", (lo, hi))
        share = real_number(self.power_off_share, "power_off_share")
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"power_off_share must be in [0, 1], got {self.power_off_share!r}")
        object.__setattr__(self, "power_off_share", share)
        spread = real_number(self.speed_spread, "speed_spread")
        if not 0.0 <= spread <= MAX_SPEED_SPREAD:
            raise ValueError(f"speed_spread must be in [0, {MAX_SPEED_SPREAD:g}], got {self.speed_spread!r}")
        object.__setattr__(self, "speed_spread", spread)
        if self.randomization is not None and not isinstance(self.randomization, Randomization):
            raise ValueError(f"randomization must be a Randomization or None, got {self.randomization!r}")
        object.__setattr__(self, "clutch_temperature_range", temperature_range(self.clutch_temperature_range))

    def _pedal(self, u: float) -> float:
        """The pedal of a uniform number ``u`` in [0, 1): released below ``power_off_share``."""
        share, (lo, hi) = self.power_off_share, self.pedal_range
        # u < 1, so share 1 never divides; share 0 gives lo + u * (hi - lo) bit for bit
        return 0.0 if u < share else lo + (u - share) / (1.0 - share) * (hi - lo)

    def speed_kmh(self, shift: str, pedal: float, u: float | None) -> float:
        """The speed at the shift command: the schedule's, times ``1 + spread * (2 u - 1)`` for a
        uniform number ``u`` when ``speed_spread`` is on (``u`` None: the schedule's)."""
        schedule = schedule_speed_kmh(shift, pedal)
        return schedule if u is None else schedule * (1.0 + self.speed_spread * (2.0 * u - 1.0))

    def draw(self, rng: np.random.Generator, nominal: DDCTParams, options: Mapping[str, Any] | None = None) -> Scenario:
        """A scenario: the parts in ``options`` as given, the rest drawn from ``rng``.

        The generator always draws the same five numbers in the same order (shift, pedal,
        mass, mu, grade), whatever the options say, so that streams stay aligned; a
        randomization with a factor beyond those three (``Randomization.extended``) draws
        seven more right after them, always all seven, and a ``speed_spread`` above 0 one more
        after those, for the speed; then two for a randomized fade (``Randomization.fades``) and
        two for the start temperatures (``clutch_temperature_range``), each only when on.
        """
        options = checked_options(options, SCENARIO_KEYS)
        rnd = self.randomization
        u = rng.random(_N_BASE_DRAWS)
        extra = rng.random(_N_EXTRA_DRAWS) if rnd is not None and rnd.extended else None
        u_speed = float(rng.random()) if self.speed_spread > 0.0 else None
        u_fade = rng.random(len(FADE_FACTORS)) if rnd is not None and rnd.fades else None
        drawn_temperature = draw_temperatures(self.clutch_temperature_range, rng)
        shift = options.get("shift", self.shifts[min(int(u[0] * len(self.shifts)), len(self.shifts) - 1)])
        if not isinstance(shift, str):
            raise ValueError(f"unknown shift {shift!r}: reset option 'shift' must be one of {', '.join(SHIFTS)}")
        parse_shift(shift)
        pedal = _option(options, "pedal", self._pedal(u[1]))
        if not 0.0 <= pedal <= 1.0:
            raise ValueError(f"pedal must be in [0, 1], got {options.get('pedal')!r}")
        speed_kmh = _option(options, "speed_kmh", None)
        speed_kmh = self.speed_kmh(shift, pedal, u_speed) if speed_kmh is None else speed_kmh
        if not speed_kmh > 0:
            raise ValueError(f"speed_kmh must be > 0, got {options.get('speed_kmh')!r}")
        overrides = options.get("params") or {}
        if not isinstance(overrides, Mapping):
            raise ValueError(f"reset option 'params' must be a dict of DDCTParams field overrides, got {overrides!r}")
        overrides = dict(overrides)
        try:
            params = with_overrides(nominal, overrides)
        except ValueError as e:
            raise ValueError(f"reset option 'params': {e}") from e
        actuators = _actuator_option(options.get("actuators"))
        obs_noise = _option(options, "obs_noise", None)
        if obs_noise is not None and obs_noise < 0:
            raise ValueError(f"reset option 'obs_noise' must be >= 0, got {options['obs_noise']!r}")
        clutch_temperature = _clutch_temperature_option(options.get("clutch_temperature"))
        if clutch_temperature is None:
            clutch_temperature = drawn_temperature
        changes: dict[str, float] = {}
        if rnd is not None:
            obs_noise = drawn_changes(rnd, rnd.factors(u[2:5], extra), rnd.fade_factors(u_fade), params, overrides,
                                      changes, actuators, obs_noise)
        if "grade" in options:
            grade = _option(options, "grade", None)
            if not abs(grade) < 0.5:
                raise ValueError(f"grade must be a finite angle in (-0.5, 0.5) rad, got {options['grade']!r}")
            changes["road_grade"] = grade
        if changes:
            params = with_overrides(params, changes)
        return Scenario(shift=shift, speed_kmh=speed_kmh, pedal=pedal, grade=params.road_grade, params=params,
                        actuators=actuators, obs_noise=obs_noise, clutch_temperature=clutch_temperature)


def drawn_changes(rnd: Randomization, f: Mapping[str, float], fade: Mapping[str, float], params: DDCTParams,
                  overrides: Mapping[str, Any], changes: dict[str, float], actuators: dict[str, float | None],
                  obs_noise: float | None) -> float | None:
    """Write the drawn factors ``f`` (``Randomization.factors``) and ``fade``
    (``Randomization.fade_factors``) into ``changes`` (parameter overrides) and ``actuators``,
    where ``overrides`` and ``actuators`` do not set them already; returns the episode's sensor
    noise (``obs_noise`` where given, else the drawn one)."""
    changes.update({k: v for k, v in fade.items() if k not in overrides})
    if "mass" in f and "vehicle_mass" not in overrides:
        changes["vehicle_mass"] = params.vehicle_mass * f["mass"]
    if "mu_kinetic" not in overrides and "mu_static" not in overrides:
        mu_kinetic = params.mu_kinetic * f["mu_kinetic"] if "mu_kinetic" in f else params.mu_kinetic
        if "mu_kinetic" in f:
            changes["mu_kinetic"] = mu_kinetic
        if "mu_static_ratio" in f:
            changes["mu_static"] = mu_kinetic * f["mu_static_ratio"]
        elif "mu_kinetic" in f:
            changes["mu_static"] = params.mu_static * f["mu_kinetic"]
    for k in (1, 2):
        name = f"friction_radius_cl{k}"
        if name in f and name not in overrides:
            changes[name] = getattr(params, name) * f[name]
    if "engine_torque" in f and "engine_torque_factor" not in overrides:
        changes["engine_torque_factor"] = params.engine_torque_factor * f["engine_torque"]
    if "grade" in f and "road_grade" not in overrides:
        changes["road_grade"] = f["grade"]
    for name in ("clutch_time_constant", "clutch_rate_limit"):
        if name in f and name not in actuators:
            actuators[name] = f[name]
    if "obs_noise" in f and obs_noise is None:
        obs_noise = f["obs_noise"]
    return obs_noise


# Shifts as cars meet them: pedals anywhere, a fifth of them released (coasting, braking),
# speeds +-10 % around the schedule's line, and every factor of the wide randomization, static
# friction above kinetic included. The ``realistic`` suites and the training validation draw
# from it.
REALISTIC = ScenarioDistribution(randomization=WIDE, power_off_share=0.2, speed_spread=0.1)


def written_out(distribution: ScenarioDistribution, rng: np.random.Generator, nominal: DDCTParams,
                shift: str) -> dict[str, Any]:
    """One draw of ``distribution`` for ``shift``, written out as reset options for fixed suites:
    the pedal, the speed (km/h, rounded to 1e-6) and the car (``randomized_options``)."""
    pedal = round(distribution._pedal(float(rng.random())), 6)
    u_speed = float(rng.random()) if distribution.speed_spread > 0.0 else None
    return {"shift": shift, "speed_kmh": round(distribution.speed_kmh(shift, pedal, u_speed), 6), "pedal": pedal,
            **written_car(distribution.randomization, distribution.clutch_temperature_range, rng, nominal)}


def written_car(randomization: Randomization | None, clutch_temperature_range: tuple[float, float] | None,
                rng: np.random.Generator, nominal: DDCTParams) -> dict[str, Any]:
    """A drawn car and start temperatures written out as reset options for fixed suites: the
    car of ``randomization`` (``randomized_options``; none without it), then each clutch's start
    temperature uniform in the checked ``clutch_temperature_range`` (C, rounded to 1e-3; none
    without it)."""
    out = randomized_options(randomization, rng, nominal) if randomization is not None else {}
    temperatures = draw_temperatures(clutch_temperature_range, rng)
    if temperatures is not None:
        out["clutch_temperature"] = [round(t, 3) for t in temperatures]
    return out


_ACTUATOR_OPTIONS = ("clutch_time_constant", "clutch_rate_limit")


class HardShiftReplay:
    """A pool of hard shifts that later resets start again: training on the rare cases.

    A uniform draw meets a hard corner of the distribution (a low-speed downshift up a steep
    grade, a full-pedal breakaway on sticky facings) a few times in ten thousand shifts, too
    seldom for a policy that does well elsewhere to keep it; replaying the shifts a policy has
    just got wrong is prioritized level replay (Jiang, Grefenstette and Rocktaeschel 2021) with
    the simplest score, hard or not. ``add`` pools whole scenarios (car, grade, shift, pedal;
    the oldest go beyond ``size``), and ``take`` gives each reset a pooled scenario with
    probability ``share``, taking it out of the pool: it comes back only if it is hard again,
    and at most ``max_replays`` times, so that shifts no policy gets right (some are physically
    out of reach) do not crowd the pool. Decisions come from the pool's own generator
    (``reseed``), so a seeded run replays the same.
    """

    def __init__(self, share: float, size: int = 256, max_replays: int = 3, seed: int | None = None) -> None:
        share = real_number(share, "replay_hard")
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"replay_hard must be in [0, 1], got {share!r}")
        for name, value in (("size", size), ("max_replays", max_replays)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"the replay pool's {name} must be an integer >= 1, got {value!r}")
        self.share, self.size, self.max_replays = share, int(size), int(max_replays)
        self.pool: list[tuple[Scenario, int]] = []
        self.rng = np.random.default_rng(seed)

    def reseed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def add(self, scenarios: Sequence[Scenario], replays: Sequence[int]) -> None:
        """Pool hard ``scenarios``, each with the number of times it has been replayed so far."""
        self.pool.extend((s, int(r)) for s, r in zip(scenarios, replays, strict=True) if r < self.max_replays)
        del self.pool[:max(len(self.pool) - self.size, 0)]

    def take(self, n: int) -> list[tuple[Scenario, int] | None]:
        """One entry per reset: (a pooled scenario, its replays so far) to start again, or None
        to draw a new one."""
        out: list[tuple[Scenario, int] | None] = []
        for u in self.rng.random(n):
            if self.pool and u < self.share:
                k = int(self.rng.integers(len(self.pool)))
                self.pool[k], self.pool[-1] = self.pool[-1], self.pool[k]
                out.append(self.pool.pop())
            else:
                out.append(None)
        return out


def _option(options: Mapping[str, Any], key: str, default: float | None) -> float | None:
    """A numeric reset option as a finite float (``default`` when absent), else ``ValueError`` naming it."""
    if key not in options:
        return None if default is None else float(default)
    return real_number(options[key], f"reset option {key!r}")


def _actuator_option(value: Any) -> dict[str, float | None]:
    """The reset option ``actuators``: a dict of the clutch fields of ``ActuatorConfig``, checked."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"reset option 'actuators' must be a dict with keys {', '.join(_ACTUATOR_OPTIONS)}, "
                         f"got {value!r}")
    unknown = sorted(set(value) - set(_ACTUATOR_OPTIONS), key=repr)
    if unknown:
        raise ValueError(f"reset option 'actuators': unknown key(s) {unknown}; known: {', '.join(_ACTUATOR_OPTIONS)} "
                         "(the engine lag is the env's constructor argument)")
    try:
        checked = ActuatorConfig(**value)  # validates the values
    except ValueError as e:
        raise ValueError(f"reset option 'actuators': {e}") from e
    return {k: getattr(checked, k) for k in value}


def _clutch_temperature_option(value: Any) -> tuple[float, float] | None:
    """The reset option ``clutch_temperature``: one temperature (C) for both clutches or a pair
    (CL1, CL2), each finite and within ``ddct_gym.thermal.TEMPERATURE_RANGE_C``."""
    if value is None:
        return None
    name = "reset option 'clutch_temperature'"
    if isinstance(value, (str, bytes, Mapping)):
        raise ValueError(f"{name} must be a temperature in C or a pair (CL1, CL2) of them, got {value!r}")
    if isinstance(value, (Sequence, np.ndarray)):
        pair = list(value)
        if len(pair) != 2:
            raise ValueError(f"{name} must be one temperature in C or a pair (CL1, CL2), got {value!r}")
        return (check_temperature(pair[0], f"{name} (CL1)"), check_temperature(pair[1], f"{name} (CL2)"))
    t = check_temperature(value, name)
    return (t, t)


def checked_options(options: Mapping[str, Any] | None, known: Sequence[str]) -> dict[str, Any]:
    """A reset's options as a dict, ``ValueError`` for a non-dict or a key not in ``known``."""
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
    options = dict(options or {})
    unknown = sorted(set(options) - set(known), key=repr)
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; known: {', '.join(known)}")
    return options


def draw_temperatures(bounds: tuple[float, float] | None, rng: np.random.Generator) -> tuple[float, float] | None:
    """Start temperatures (CL1, CL2), C, uniform in ``bounds`` from two numbers of ``rng`` (None,
    drawing none, without bounds)."""
    if bounds is None:
        return None
    u = rng.random(2)
    return (_between(bounds, float(u[0])), _between(bounds, float(u[1])))


def _between(bounds: tuple[float, float], u: float) -> float:
    return float(bounds[0] + u * (bounds[1] - bounds[0]))


def scenario_dicts(shifts: Sequence[str] = SHIFTS, pedals: Sequence[float] = (0.0, 0.3, 0.6, 0.9)) -> list[dict]:
    """Reset-option dicts for every shift at every pedal (speeds from the schedule)."""
    return [{"shift": s, "pedal": float(p)} for p in pedals for s in shifts]
