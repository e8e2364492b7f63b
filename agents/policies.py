"""Policies by their spec on the command line: the baselines, an agent folder, an RLlib checkpoint.

- ``paper`` / ``paper:time_scale=X``: the paper's controller (``baselines.PaperController``);
- ``ramp``: the open-loop ramp (``baselines.OpenLoopRamp``);
- an agent folder (``agents.loading.load_agent``);
- ``rllib:CHECKPOINT_DIR``: an RLlib checkpoint (``agents.integrations.rllib``; needs the ray extra);
- for launch suites: ``launch`` / ``launch:time_scale=X`` (``baselines.LaunchController``), or an
  agent folder trained on DDCTLaunch-v0 (``launch_agent``).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any


def make_policy(spec: str, trust_pickles: bool = False) -> tuple[Any, Any, dict[str, Any]]:
    """(policy, env wrapper or None, the env arguments it acts under) for a policy spec."""
    from baselines import OpenLoopRamp, PaperController

    if spec == "paper":
        return PaperController(), None, {}
    scale = time_scale_of(spec, "paper")
    if scale is not None:
        return PaperController(time_scale=scale), None, {}
    if spec == "ramp":
        return OpenLoopRamp(), None, {}
    if spec.startswith("rllib:"):  # an RLlib checkpoint (agents/integrations/rllib.py; needs the ray extra)
        from agents.integrations.rllib import load_policy

        policy, env_kwargs = load_policy(spec.removeprefix("rllib:"), trust_pickles=trust_pickles)
        return policy, None, env_kwargs
    if Path(spec).is_dir():
        from agents.loading import load_agent
        from agents.sb3_loading import acting_env_kwargs

        policy, wrap, config = load_agent(spec, trust_pickles=trust_pickles)
        if config.get("env_id") == "DDCTLaunch-v0":
            raise ValueError(f"policy {spec!r} is a DDCTLaunch-v0 agent: evaluate it on launch suites "
                             "(--suite launch,launch_abuse), or in a drive's launch windows as SHIFT+LAUNCH")
        return policy, wrap, acting_env_kwargs(config)
    hint = f" (no folder {spec})" if ("/" in spec or Path(spec).exists()) else ""
    raise ValueError(f"unknown policy {spec!r}{hint}: use paper, paper:time_scale=X, ramp, an agent folder "
                     "or rllib:CHECKPOINT_DIR")


def time_scale_of(spec: str, controller: str) -> float | None:
    """The X of a ``controller:time_scale=X`` spec (None for another spec), else ``ValueError``."""
    match = re.fullmatch(rf"{controller}:time_scale=(.*)", spec)
    if not match:
        return None
    try:
        scale = float(match.group(1))
    except ValueError:
        scale = math.nan
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"policy {spec!r}: time_scale must be a finite number > 0")
    return scale


def launch_policy(spec: str) -> Any:
    """A fresh launch controller of a spec: ``launch`` or ``launch:time_scale=X``."""
    from baselines import LaunchController

    if spec == "launch":
        return LaunchController()
    scale = time_scale_of(spec, "launch")
    if scale is not None:
        return LaunchController(time_scale=scale)
    raise ValueError(f"policy {spec!r} does not drive launches: launch suites take launch, launch:time_scale=X "
                     "or a DDCTLaunch-v0 agent folder")


def launch_agent(spec: str, trust_pickles: bool = False) -> tuple[Any, dict[str, Any]]:
    """(policy, the env arguments it acts under) of a launch spec: the launch controller's
    (``launch_policy``), or an agent folder trained on DDCTLaunch-v0 (its config's ``env_id``)."""
    if not Path(spec).is_dir():
        return launch_policy(spec), {}
    from agents.loading import load_agent
    from agents.sb3_loading import acting_env_kwargs

    policy, wrap, config = load_agent(spec, trust_pickles=trust_pickles)
    if config.get("env_id") != "DDCTLaunch-v0" or wrap is not None:
        raise ValueError(f"policy {spec!r} is not a DDCTLaunch-v0 agent (its config.json has no env_id "
                         "DDCTLaunch-v0): launch suites take launch, launch:time_scale=X or a launch agent folder")
    return policy, acting_env_kwargs(config)
