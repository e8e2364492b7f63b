"""Load a trained agent folder (``model.zip``, ``vecnormalize.pkl``, ``config.json``) as a policy.

The folder is what ``train.py`` writes; an rl-zoo3 run folder (``DDCTShift-v0.zip`` plus
``DDCTShift-v0/vecnormalize.pkl``) loads too. ``load_agent`` returns a policy with SB3's
``predict`` for raw DDCTShift-v0 observations and, for residual agents, the env wrapper the
policy expects (``ddct_gym.rollout.rollout(policy, scenarios, wrap=wrap)``).
"""

from __future__ import annotations

import json
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ALGOS = ("ppo", "sac")


class SB3Policy:
    """A trained SB3 model behind the observation normalization it was trained with."""

    def __init__(self, model: Any, obs_rms: Any | None = None, clip_obs: float = 10.0, epsilon: float = 1e-8) -> None:
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = clip_obs
        self.epsilon = epsilon

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if self.obs_rms is not None:
            obs = np.clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
                          -self.clip_obs, self.clip_obs).astype(np.float32)
        action, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        return np.asarray(action, dtype=np.float32), state


def agent_policy(model: Any, config: dict[str, Any], obs_rms: Any | None = None, clip_obs: float = 10.0,
                 epsilon: float = 1e-8) -> Any:
    """The policy of a trained model for the step-level env (a plan agent acts through its plans)."""
    policy = SB3Policy(model, obs_rms, clip_obs, epsilon)
    if config.get("plan_only"):
        from agents.residual import PlanPolicy

        return PlanPolicy(policy)
    return policy


def acting_env_kwargs(config: dict[str, Any]) -> dict[str, Any]:
    """The env arguments an agent must be evaluated under: the action mode it acts in (the
    scenarios, and so the cars, come from the suite)."""
    mode = config.get("env_kwargs", {}).get("action_mode", "absolute")
    return {"action_mode": mode} if mode != "absolute" else {}


def _algo_class(name: str) -> Any:
    from stable_baselines3 import PPO, SAC

    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(ALGOS)}")
    return {"ppo": PPO, "sac": SAC}[name]


def residual_wrapper(config: dict[str, Any], folder: str | Path | None = None) -> Callable[[Any], Any] | None:
    """The env wrapper a residual agent acts through; ``folder`` is where a ``residual_planner``
    path is looked up first (an agent folder ships its planner inside it)."""
    if not config.get("residual"):
        return None
    from agents.residual import THROTTLE_SHARE, PlannedResidual, ResidualVectorEnv
    from baselines import PaperController

    scale = float(config.get("residual_scale", 0.3))
    share = float(config.get("residual_throttle_share", THROTTLE_SHARE))
    tempo, release = config.get("residual_tempo"), config.get("residual_release")
    flag = bool(config.get("residual_plan_flag", False))
    planner_path = config.get("residual_planner")
    if planner_path:
        inside = Path(folder or ".") / planner_path
        planner = load_agent(inside if inside.exists() else planner_path)[0].plan_policy
        return lambda venv: PlannedResidual(ResidualVectorEnv(venv, PaperController(), scale, share, tempo, release),
                                            planner)
    return lambda venv: ResidualVectorEnv(venv, PaperController(), scale, share, tempo, release, flag)


def load_agent(folder: str | Path) -> tuple[Any, Callable[[Any], Any] | None, dict[str, Any]]:
    """(policy, env wrapper or None, config) of a train.py agent folder or an rl-zoo3 run folder."""
    folder = Path(folder)
    config_path = folder / "config.json"
    if config_path.exists():
        config = json.loads(config_path.read_text())
        model_path, norm_path = folder / "model.zip", folder / "vecnormalize.pkl"
    else:  # rl-zoo3: <folder>/DDCTShift-v0.zip and <folder>/DDCTShift-v0/vecnormalize.pkl
        zips = sorted(folder.glob("*.zip"))
        if not zips:
            raise ValueError(f"{folder}: no config.json (train.py) and no model zip (rl-zoo3) found")
        model_path = zips[0]
        norm_path = folder / model_path.stem / "vecnormalize.pkl"
        algo = folder.parent.name.lower()  # rl-zoo3 writes logs/<algo>/<env id>_<run>/
        if algo not in ALGOS:
            raise ValueError(f"{folder}: an rl-zoo3 run folder must sit in a folder named after its algorithm "
                             f"({', '.join(ALGOS)}), got {folder.parent.name!r}")
        config = {"algo": algo, "residual": False, "env_kwargs": {}}
    return load_model(model_path, norm_path, config, folder)


def load_model(model_path: Path, norm_path: Path, config: dict[str, Any], folder: Path | None = None
               ) -> tuple[Any, Callable[[Any], Any] | None, dict[str, Any]]:
    """(policy, env wrapper or None, config) of one saved model (a folder's, or a checkpoint's)
    and its normalization statistics, under a run's ``config``."""
    model = _algo_class(config["algo"]).load(model_path, device="cpu")
    obs_rms, clip_obs, epsilon = None, 10.0, 1e-8
    if norm_path.exists():
        with open(norm_path, "rb") as f:
            vecnorm = pickle.load(f)
        if getattr(vecnorm, "norm_obs", False):
            obs_rms, clip_obs, epsilon = vecnorm.obs_rms, vecnorm.clip_obs, vecnorm.epsilon
    return agent_policy(model, config, obs_rms, clip_obs, epsilon), residual_wrapper(config, folder), config
