"""Baseline shift controllers: the paper's controller and an open-loop ramp.

    from baselines import PaperController, OpenLoopRamp

Both follow SB3's ``predict(obs, state=None, episode_start=None, deterministic=True)`` on
batched observations of ``DDCTShift-v0`` (absolute action mode) and need no arguments; run
them over scenarios with ``ddct_gym.rollout.rollout``. ``controller_front`` is the paper
controller's ``time_scale`` front over a set of scenarios, ``controller_sweep`` its rollouts.
"""

from baselines.open_loop import OpenLoopRamp
from baselines.paper_controller import (
    FRONT_TIME_SCALES,
    PaperController,
    PaperGains,
    controller_front,
    controller_sweep,
)

__all__ = ["FRONT_TIME_SCALES", "OpenLoopRamp", "PaperController", "PaperGains", "controller_front",
           "controller_sweep"]
