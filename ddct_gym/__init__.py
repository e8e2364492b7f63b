"""ddct-gym: gearshift control of dry dual-clutch transmissions as a Gymnasium environment."""

from ddct_gym.driveline import ActuatorConfig, Driveline
from ddct_gym.engine import EngineMap
from ddct_gym.params import DDCTParams

__all__ = ["ActuatorConfig", "DDCTParams", "Driveline", "EngineMap"]

import gymnasium as _gym

from ddct_gym.env import TASK_KWARGS as _TASK_KWARGS

if "DDCTShift-v0" not in _gym.registry:
    _gym.register(
        id="DDCTShift-v0",
        entry_point="ddct_gym.env:DDCTShiftEnv",
        vector_entry_point="ddct_gym.env:DDCTShiftVectorEnv",
        kwargs=_TASK_KWARGS,
    )

if "DDCTLaunch-v0" not in _gym.registry:
    _gym.register(
        id="DDCTLaunch-v0",
        entry_point="ddct_gym.launch:DDCTLaunchEnv",
        vector_entry_point="ddct_gym.launch:DDCTLaunchVectorEnv",
    )

if "DDCTDrive-v0" not in _gym.registry:
    _gym.register(
        id="DDCTDrive-v0",
        entry_point="ddct_gym.drive_env:DDCTDriveEnv",
        vector_entry_point="ddct_gym.drive_env:DDCTDriveVectorEnv",
    )
