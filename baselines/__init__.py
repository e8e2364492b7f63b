"""Baseline shift controllers: the paper's controller and an open-loop ramp.

    from baselines import PaperController, OpenLoopRamp

Both follow SB3's ``predict(obs, state=None, episode_start=None, deterministic=True)`` on
batched observations of ``DDCTShift-v0`` (absolute action mode) and need no arguments.
"""

from baselines.open_loop import OpenLoopRamp
from baselines.paper_controller import FRONT_TIME_SCALES, PaperController, PaperGains

__all__ = ["FRONT_TIME_SCALES", "OpenLoopRamp", "PaperController", "PaperGains"]
