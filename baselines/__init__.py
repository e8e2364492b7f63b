"""Baseline shift controllers: the paper's controller and an open-loop ramp.

    from baselines import PaperController, OpenLoopRamp

Both follow SB3's ``predict(obs, state=None, episode_start=None, deterministic=True)`` on
batched observations of ``DDCTShift-v0`` (absolute action mode) and need no arguments.
"""

from baselines.open_loop import OpenLoopRamp
from baselines.paper_controller import PaperController, PaperGains

__all__ = ["OpenLoopRamp", "PaperController", "PaperGains"]
