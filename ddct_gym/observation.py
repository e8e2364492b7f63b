"""Observation layout of DDCTShift-v0: what a transmission control unit measures.

Shared by the environment and by controllers that read observations (``baselines``), so
that both agree on what index holds what and in which scale. The observation is
``raw / SCALE``, clipped into ``[LOW, HIGH]`` and cast to float32; ``decode`` undoes the
scaling.

Never observed: the true vehicle mass, friction coefficient or road grade.
"""

from __future__ import annotations

import numpy as np

from ddct_gym.params import RPM_TO_RAD_S

# (name, scale, low, high, meaning); raw value = observation * scale.
_LAYOUT: tuple[tuple[str, float, float, float, str], ...] = (
    ("omega_e", 7000 * RPM_TO_RAD_S, 0.0, 1.5, "engine speed (rad/s)"),
    ("omega_cl1", 7000 * RPM_TO_RAD_S, -0.5, 3.0, "CL1 disc speed (rad/s)"),
    ("omega_cl2", 7000 * RPM_TO_RAD_S, -0.5, 3.0, "CL2 disc speed (rad/s)"),
    ("slip1", 3000 * RPM_TO_RAD_S, -5.0, 5.0, "CL1 slip, flywheel minus disc (rad/s)"),
    ("slip2", 3000 * RPM_TO_RAD_S, -5.0, 5.0, "CL2 slip, flywheel minus disc (rad/s)"),
    ("v", 40.0, -0.5, 1.5, "vehicle speed (m/s)"),
    ("accel", 5.0, -5.0, 5.0, "measured longitudinal acceleration (m/s^2)"),
    ("T_e_est", 200.0, -1.0, 1.5, "engine torque estimate of the control unit (N m)"),
    ("F1", 6000.0, 0.0, 1.5, "applied CL1 normal force (N)"),
    ("F2", 6000.0, 0.0, 1.5, "applied CL2 normal force (N)"),
    ("throttle", 1.0, 0.0, 1.0, "applied throttle (0..1)"),
    ("pedal", 1.0, 0.0, 1.0, "driver's pedal (0..1)"),
    ("ratio_old", 15.0, 0.0, 1.5, "overall ratio of the old gear (gear x final drive)"),
    ("ratio_new", 15.0, 0.0, 1.5, "overall ratio of the new gear"),
    ("direction", 1.0, -1.0, 1.0, "+1 upshift, -1 downshift"),
    ("time", 2.0, 0.0, 1.0, "time since the shift command (s)"),
    ("T_cl1_est", 200.0, 0.0, 3.0, "CL1 torque capacity from the nominal friction model (N m)"),
    ("T_cl2_est", 200.0, 0.0, 3.0, "CL2 torque capacity from the nominal friction model (N m)"),
)

# The shift's own frame (``action_mode="shift"``): the clutch entries as off-going and oncoming
# clutch instead of CL1 and CL2, and what a control unit derives beside them: lock flags and jerk.
_FRAMED = {"omega_cl1": ("omega_off", "off-going clutch disc speed (rad/s)"),
           "omega_cl2": ("omega_on", "oncoming clutch disc speed (rad/s)"),
           "slip1": ("slip_off", "off-going clutch slip, flywheel minus disc (rad/s)"),
           "slip2": ("slip_on", "oncoming clutch slip, flywheel minus disc (rad/s)"),
           "F1": ("F_off", "applied off-going clutch force (N)"), "F2": ("F_on", "applied oncoming clutch force (N)"),
           "T_cl1_est": ("T_off_est", "off-going clutch capacity from the nominal friction model (N m)"),
           "T_cl2_est": ("T_on_est", "oncoming clutch capacity from the nominal friction model (N m)")}
_SHIFT_LAYOUT: tuple[tuple[str, float, float, float, str], ...] = (
    *((_FRAMED[r[0]][0], r[1], r[2], r[3], _FRAMED[r[0]][1]) if r[0] in _FRAMED else r for r in _LAYOUT),
    ("locked_off", 1.0, 0.0, 1.0, "1 while the off-going clutch is locked"),
    ("locked_on", 1.0, 0.0, 1.0, "1 while the oncoming clutch is locked"),
    ("jerk", 50.0, -5.0, 5.0, "change of the measured acceleration over the last step (m/s^3)"),
)

# With the clutch thermal network on (``thermal=...``), the observation ends with the control
# unit's estimate of each clutch's interface temperature: its own thermal model run on nominal
# parameters from what it measures (ddct_gym.env, Observation Space).
TEMPERATURE_SCALE_C = 300.0
_TEMPERATURES = (("temp_cl1_est", TEMPERATURE_SCALE_C, -0.2, 1.5, "CL1 interface temperature estimate (C)"),
                 ("temp_cl2_est", TEMPERATURE_SCALE_C, -0.2, 1.5, "CL2 interface temperature estimate (C)"))
_SHIFT_TEMPERATURES = (("temp_off_est", TEMPERATURE_SCALE_C, -0.2, 1.5, "off-going clutch interface temperature "
                        "estimate (C)"),
                       ("temp_on_est", TEMPERATURE_SCALE_C, -0.2, 1.5, "oncoming clutch interface temperature "
                        "estimate (C)"))


def _columns(layout: tuple[tuple[str, float, float, float, str], ...]
             ) -> tuple[tuple[str, ...], dict[str, int], np.ndarray, np.ndarray, np.ndarray, int]:
    """Names, index by name, scales, lower and upper bounds, and size of a layout."""
    names = tuple(row[0] for row in layout)
    return (names, {name: i for i, name in enumerate(names)}, np.array([row[1] for row in layout]),
            np.array([row[2] for row in layout], dtype=np.float32),
            np.array([row[3] for row in layout], dtype=np.float32), len(layout))


NAMES, INDEX, SCALE, LOW, HIGH, SIZE = _columns(_LAYOUT)
SHIFT_NAMES, SHIFT_INDEX, SHIFT_SCALE, SHIFT_LOW, SHIFT_HIGH, SHIFT_SIZE = _columns(_SHIFT_LAYOUT)
THERMAL_NAMES, THERMAL_INDEX, THERMAL_SCALE, THERMAL_LOW, THERMAL_HIGH, THERMAL_SIZE = _columns(
    _LAYOUT + _TEMPERATURES)
(SHIFT_THERMAL_NAMES, SHIFT_THERMAL_INDEX, SHIFT_THERMAL_SCALE, SHIFT_THERMAL_LOW, SHIFT_THERMAL_HIGH,
 SHIFT_THERMAL_SIZE) = _columns(_SHIFT_LAYOUT + _SHIFT_TEMPERATURES)

# clutch_frame's column order where the off-going clutch is CL2: each clutch pair swapped
_SWAP = np.array([{1: 2, 2: 1, 3: 4, 4: 3, 8: 9, 9: 8, 16: 17, 17: 16}.get(k, k) for k in range(SIZE)])

# Entries a sensor measures; optional sensor noise acts on these only.
MEASURED = np.array([INDEX[n] for n in ("omega_e", "omega_cl1", "omega_cl2", "slip1", "slip2", "v", "accel")])


def layout(framed: bool, thermal: bool) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
    """Names, scales, lower and upper bounds of the observation of a frame (the shift's or
    CL1/CL2), with or without the temperature estimates."""
    if framed:
        return ((SHIFT_THERMAL_NAMES, SHIFT_THERMAL_SCALE, SHIFT_THERMAL_LOW, SHIFT_THERMAL_HIGH) if thermal
                else (SHIFT_NAMES, SHIFT_SCALE, SHIFT_LOW, SHIFT_HIGH))
    return (THERMAL_NAMES, THERMAL_SCALE, THERMAL_LOW, THERMAL_HIGH) if thermal else (NAMES, SCALE, LOW, HIGH)


def decode(obs: np.ndarray) -> np.ndarray:
    """Raw SI values from (a batch of) observations; of the CL1/CL2 layout's first ``SIZE``
    entries when the temperature estimates follow them."""
    return np.asarray(obs, dtype=float)[..., :SIZE] * SCALE


def clutch_frame(obs: np.ndarray, old_is_cl1: np.ndarray) -> np.ndarray:
    """The CL1/CL2 layout (N, ``SIZE``) of shift-frame observations (N, ``SHIFT_SIZE``), given
    which sub-envs shift away from CL1: for controllers written for the CL1/CL2 frame."""
    obs = np.asarray(obs)
    framed = obs[:, :SIZE]
    return np.where(np.asarray(old_is_cl1, dtype=bool)[:, None], framed, framed[:, _SWAP])
