"""The env classes' own defaults under ``gymnasium.make``: the bare contract (absolute actions,
the nominal car, no shaping) that the contract tests check. ``DDCTShift-v0`` itself is the
registered task (``ddct_gym.env.TASK_KWARGS``), tested as such in ``test_env.py``."""

import gymnasium

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)

BARE_ENV_ID = "DDCTShiftBare-v0"

if BARE_ENV_ID not in gymnasium.registry:
    gymnasium.register(BARE_ENV_ID, entry_point="ddct_gym.env:DDCTShiftEnv",
                       vector_entry_point="ddct_gym.env:DDCTShiftVectorEnv")
