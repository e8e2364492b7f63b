"""Baseline controllers: the paper's shift controller, an open-loop ramp, and a launch controller.

    from baselines import PaperController, OpenLoopRamp, LaunchController

Both follow SB3's ``predict(obs, state=None, episode_start=None, deterministic=True)`` on
batched observations of ``DDCTShift-v0`` in either action mode (shift-frame observations go
through ``baselines.shift_frame.InShiftFrame``) and need no arguments; run
them over scenarios with ``ddct_gym.rollout.rollout``. ``controller_front`` is the paper
controller's ``time_scale`` front over a set of scenarios, ``controller_sweep`` its rollouts.
``LaunchController`` drives ``DDCTLaunch-v0`` (``ddct_gym.launch_rollout.launch_rollout``).
"""

from baselines.launch_controller import LAUNCH_TIME_SCALES, LaunchController, LaunchGains
from baselines.open_loop import OpenLoopRamp
from baselines.paper_controller import (
    FRONT_TIME_SCALES,
    PaperController,
    PaperGains,
    controller_front,
    controller_sweep,
)

__all__ = ["FRONT_TIME_SCALES", "LAUNCH_TIME_SCALES", "LaunchController", "LaunchGains", "OpenLoopRamp",
           "PaperController", "PaperGains", "controller_front", "controller_sweep"]
