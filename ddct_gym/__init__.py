"""ddct-gym: gearshift control of dry dual-clutch transmissions as a Gymnasium environment."""

from ddct_gym.driveline import ActuatorConfig, Driveline
from ddct_gym.engine import EngineMap
from ddct_gym.params import DDCTParams

__all__ = ["ActuatorConfig", "DDCTParams", "Driveline", "EngineMap"]

import gymnasium as _gym

from ddct_gym.env import TASK_KWARGS as _TASK_KWARGS

# id, entry point, vector entry point, the task's arguments
_ENVS = (("DDCTShift-v0", "ddct_gym.env:DDCTShiftEnv", "ddct_gym.sharded:make_vector_env", _TASK_KWARGS),
         ("DDCTLaunch-v0", "ddct_gym.launch:DDCTLaunchEnv", "ddct_gym.launch:DDCTLaunchVectorEnv", None),
         ("DDCTDrive-v0", "ddct_gym.drive_env:DDCTDriveEnv", "ddct_gym.drive_env:DDCTDriveVectorEnv", None))
for _id, _entry_point, _vector_entry_point, _kwargs in _ENVS:
    if _id not in _gym.registry:
        _gym.register(id=_id, entry_point=_entry_point, vector_entry_point=_vector_entry_point, kwargs=_kwargs)
