"""ddct-gym: gearshift control of dry dual-clutch transmissions as a Gymnasium environment."""

from ddct_gym.driveline import ActuatorConfig, Driveline
from ddct_gym.engine import EngineMap
from ddct_gym.params import DDCTParams

__all__ = ["ActuatorConfig", "DDCTParams", "Driveline", "EngineMap"]
