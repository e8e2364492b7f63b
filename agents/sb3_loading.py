"""SB3 agent folders (``agents.folder``) as policies, without running any code that a folder holds.

An agent's ``config.json`` says what it is: its algorithm; its kind and the kind's settings
(``agent``, ``correction``, ``plan``, as ``agents.kinds.AgentSpec`` writes them); its env
arguments; its hyperparameters, including the policy class name and ``policy_kwargs``. The
policy is built afresh from it and the spaces the agent acts in, and ``policy.pth`` is read
into it with ``torch.load(weights_only=True)`` (tensors only). ``normalization.json`` holds the
observation and return normalization statistics (SB3's ``VecNormalize``: ``obs_rms``,
``clip_obs``, ``epsilon``, ``norm_obs``, ...). SB3's ``model.zip`` is never opened here: SB3
unpickles parts of it, and unpickling can run arbitrary code.

An rl-zoo3 run folder (pickles only) loads only with ``trust_pickles=True``, with a warning;
``convert`` rewrites a trusted one once.
"""

from __future__ import annotations

import json
import math
import shutil
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents import folder as agent_folder
from agents.folder import CONFIG_FILE, LEGACY_NORMALIZATION_FILE, NORMALIZATION_FILE, POLICY_FILE, AgentFormatError
from agents.frame_stack import ObservationStack, frame_stack_of, stacked_space

ALGOS = ("ppo", "sac", "tqc")
# Policy classes a config may name, per algorithm ("MlpPolicy" is SB3's, or sb3-contrib's, for each).
POLICY_CLASSES = {"ppo": ("MlpPolicy",), "sac": ("MlpPolicy",), "tqc": ("MlpPolicy",)}
# Activation functions a policy_kwargs ``activation_fn`` may name (torch.nn classes).
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid")


# ---------------------------------------------------------------------------------------------
# Policies


class SB3Policy:
    """A trained SB3 model, or an SB3 policy (which acts through the same ``predict``), behind the
    observation normalization it was trained with and, with ``frame_stack`` k > 1, the stack of
    its last k normalized observations (``agents.frame_stack``: ``predict`` then needs the
    ``episode_start`` flags of each step)."""

    def __init__(self, model: Any, obs_rms: Any | None = None, clip_obs: float = 10.0, epsilon: float = 1e-8,
                 frame_stack: int = 1) -> None:
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = clip_obs
        self.epsilon = epsilon
        self.frame_stack = frame_stack
        self._stack = ObservationStack(frame_stack) if frame_stack > 1 else None

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if self.obs_rms is not None:
            obs = np.clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
                          -self.clip_obs, self.clip_obs).astype(np.float32)
        if self._stack is not None:
            single = obs.ndim == 1
            obs = self._stack.update(obs[None] if single else obs, episode_start)
            obs = obs[0] if single else obs
        action, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        return np.asarray(action, dtype=np.float32), state


def model_frames(model: Any, vecnorm: Any) -> int:
    """How many observations a model in training sees in one of its inputs: its observation
    width over that of its ``VecNormalize`` (one, for a policy without spaces such as a controller)."""
    seen, one = getattr(model, "observation_space", None), getattr(vecnorm, "observation_space", None)
    return seen.shape[0] // one.shape[0] if seen is not None and one is not None else 1


def training_policy(model: Any, vecnorm: Any) -> SB3Policy:
    """The policy of a model in training, behind its ``VecNormalize`` (``vecnorm``), stacking as
    many observations as the model sees (``model_frames``)."""
    return SB3Policy(model, vecnorm.obs_rms if vecnorm.norm_obs else None, vecnorm.clip_obs, vecnorm.epsilon,
                     frame_stack=model_frames(model, vecnorm))


def acting_env_kwargs(config: dict[str, Any]) -> dict[str, Any]:
    """The env arguments an agent must be evaluated under: the action mode it acts in and the
    safety shield it was trained through (the scenarios, and so the cars, come from the suite)."""
    env = config.get("env_kwargs") or {}
    mode = env.get("action_mode", "absolute")
    return {**({"action_mode": mode} if mode != "absolute" else {}), **({"shield": True} if env.get("shield") else {})}


def algo_class(name: str) -> Any:
    """SB3's class of an algorithm of ``ALGOS`` (TQC: sb3-contrib's)."""
    from stable_baselines3 import PPO, SAC

    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(ALGOS)}")
    if name == "tqc":
        from sb3_contrib import TQC

        return TQC
    return {"ppo": PPO, "sac": SAC}[name]


def policy_kwargs_for_sb3(kwargs: dict[str, Any], source: str = "policy_kwargs") -> dict[str, Any]:
    """JSON ``policy_kwargs`` (``activation_fn`` by name, e.g. "ReLU") as SB3 takes them."""
    import torch.nn as nn

    if not isinstance(kwargs, dict):
        raise AgentFormatError(f"{source}: policy_kwargs must be a dict, got {type(kwargs).__name__}")
    out = dict(kwargs)
    if "activation_fn" in out:
        name = out["activation_fn"]
        if name not in ACTIVATIONS:
            raise AgentFormatError(f"{source}: activation_fn {name!r} is not one of {', '.join(ACTIVATIONS)}")
        out["activation_fn"] = getattr(nn, name)
    return out


def policy_kwargs_to_json(kwargs: dict[str, Any], source: str = "policy_kwargs") -> dict[str, Any]:
    """SB3 ``policy_kwargs`` as JSON data (``activation_fn`` by name); anything else that is
    not plain data is refused."""
    import torch.nn as nn

    out = dict(kwargs)
    value = out.get("activation_fn")
    if isinstance(value, type):
        if not (issubclass(value, nn.Module) and getattr(nn, value.__name__, None) is value
                and value.__name__ in ACTIVATIONS):
            raise AgentFormatError(f"{source}: activation_fn {value!r} is not one of {', '.join(ACTIVATIONS)}")
        out["activation_fn"] = value.__name__
    try:
        return agent_folder.plain_data(out, f"{source}: policy_kwargs")
    except ValueError as e:
        raise AgentFormatError(str(e)) from None


def _policy_class(algo: str, name: str, source: str) -> Any:
    if name not in POLICY_CLASSES.get(algo, ()):
        raise AgentFormatError(f"{source}: policy class {name!r} is not one a {algo} agent may use "
                               f"({', '.join(POLICY_CLASSES.get(algo, ()))})")
    if algo == "ppo":
        from stable_baselines3.ppo import MlpPolicy
    elif algo == "tqc":
        from sb3_contrib.tqc import MlpPolicy
    else:
        from stable_baselines3.sac import MlpPolicy
    return MlpPolicy


def agent_spaces(config: dict[str, Any]) -> tuple[Any, Any]:
    """(observation space, action space) of one sub-env as the agent acts in it: the env in the
    agent's action mode (``ddct_gym.env.observation_space(mode)``, ``ACTION_SPACE``), through its
    kind's wrapper. A plan agent's are those it trained with in ``PlanBanditVectorEnv``; a
    DDCTLaunch-v0 agent's (``env_id``) those of the launch env, thermal network on; with a
    ``frame_stack`` of k, k stacked observations (``agents.frame_stack``)."""
    from ddct_gym.env import DDCTShiftVectorEnv
    from ddct_gym.launch import DDCTLaunchVectorEnv

    env_class = DDCTLaunchVectorEnv if config.get("env_id") == "DDCTLaunch-v0" else DDCTShiftVectorEnv
    venv = env_class(num_envs=1, **acting_env_kwargs(config))
    wrap = agent_spec(config).wrapper()
    if wrap is not None:
        venv = wrap(venv)
    k = frames(config, CONFIG_FILE)
    return stacked_space(venv.single_observation_space, k), venv.single_action_space


def build_policy(config: dict[str, Any], observation_space: Any, action_space: Any,
                 source: str = CONFIG_FILE) -> Any:
    """A freshly constructed SB3 policy of the class and ``policy_kwargs`` the config names."""
    import torch

    algo = config.get("algo")
    if algo not in ALGOS:
        raise AgentFormatError(f"{source}: algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    hp = config.get("hyperparams") or {}
    cls = _policy_class(algo, hp.get("policy", "MlpPolicy"), source)
    kwargs = policy_kwargs_for_sb3(hp.get("policy_kwargs") or {}, source)
    kwargs.setdefault("use_sde", bool(hp.get("use_sde", False)))  # SB3's algorithms pass it on
    with torch.random.fork_rng(devices=[]):  # building draws initial weights: leave torch's RNG as it was
        try:
            policy = cls(observation_space, action_space, lambda _: 0.0, **kwargs)
        except (TypeError, ValueError) as e:
            raise AgentFormatError(f"{source}: cannot build the {algo} policy {hp.get('policy', 'MlpPolicy')} "
                                   f"from its policy_kwargs {hp.get('policy_kwargs') or {}}: {e}") from None
    return policy.to("cpu")


def load_weights(policy: Any, path: Path, config: dict[str, Any], source: str = CONFIG_FILE,
                 state: dict[str, Any] | None = None) -> None:
    """Load ``path``'s weights (``state``, when already read) into ``policy``; a disagreement
    with the config says what disagrees."""
    state = agent_folder.read_weights(path) if state is None else state
    _check_algo(state, path, config, source)
    mismatch = state_mismatch(policy.state_dict(), state)
    if mismatch:
        raise AgentFormatError(f"{path} does not fit the policy {source} describes: {mismatch} (the policy class or "
                               "policy_kwargs, or the observation or action size of the agent's action mode, kind and "
                               "plan settings)")
    policy.load_state_dict(state, strict=True)


def _check_algo(state: dict[str, Any], path: Path, config: dict[str, Any], source: str) -> None:
    """The config's algorithm against the one whose policy the weights are (by their parameter
    names; SAC's and TQC's share them: a TQC critic puts out its quantiles, a SAC critic one value)."""
    algo, held = config.get("algo"), None
    if any(k.startswith(("actor.", "critic.")) for k in state):
        widths = layer_widths(state, "critic.qf0.")
        held = "tqc" if widths and widths[-1] > 1 else "sac"
    elif any(k.startswith(("mlp_extractor.", "value_net.", "action_net.")) for k in state):
        held = "ppo"
    if held is not None and held != algo:
        raise AgentFormatError(f"{source} says algo {algo!r}, but {path} holds {held.upper()} weights "
                               f"(parameters {', '.join(sorted(state)[:3])}, ...)")


def state_mismatch(expected: dict[str, Any], state: dict[str, Any]) -> str | None:
    """How a state_dict ``state`` fails to fit a module whose own is ``expected`` (its parameter
    names and shapes, exactly), or None when it fits."""
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or unexpected:
        return f"missing {missing[:4]}, unexpected {unexpected[:4]}"
    for name, tensor in expected.items():
        if tuple(state[name].shape) != tuple(tensor.shape):
            return f"{name} has shape {tuple(state[name].shape)} in the weights, {tuple(tensor.shape)} from the config"
    return None


# Where each algorithm's policy keeps its hidden layers: net_arch part -> (state_dict prefix,
# whether the last layer under it is the output rather than a hidden layer).
_HIDDEN_LAYERS = {"ppo": {"pi": ("mlp_extractor.policy_net.", False), "vf": ("mlp_extractor.value_net.", False)},
                  "sac": {"pi": ("actor.latent_pi.", False), "qf": ("critic.qf0.", True)},
                  "tqc": {"pi": ("actor.latent_pi.", False), "qf": ("critic.qf0.", True)}}
_DEFAULT_NET_ARCH = {"ppo": [64, 64], "sac": [256, 256], "tqc": [256, 256]}


def check_net_arch(config: dict[str, Any], state: dict[str, Any], path: Path, source: str) -> None:
    """``policy_kwargs.net_arch`` against the hidden layers' widths in the weights, before the
    policy is built: a few bytes of config can ask for a network that takes minutes to build."""
    algo = config.get("algo")
    if algo not in _HIDDEN_LAYERS:
        return
    _check_algo(state, path, config, source)
    arch = ((config.get("hyperparams") or {}).get("policy_kwargs") or {}).get("net_arch", _DEFAULT_NET_ARCH[algo])
    wanted = {part: arch for part in _HIDDEN_LAYERS[algo]} if isinstance(arch, list) else arch
    if not isinstance(wanted, dict):
        return  # building the policy names the malformed net_arch
    for part, (prefix, has_output) in _HIDDEN_LAYERS[algo].items():
        widths = layer_widths(state, prefix)
        widths = widths[:-1] if has_output else widths
        if part in wanted and wanted[part] != widths:
            raise AgentFormatError(f"{source}: policy_kwargs.net_arch asks for {part} layers {wanted[part]}, but "
                                   f"{path} holds {widths}; fix net_arch or use the weights the run wrote")


def layer_widths(state: dict[str, Any], prefix: str) -> list[int]:
    """The output widths of the linear layers ``prefix``<index>.weight, in index order."""
    layers = []
    for name, tensor in state.items():
        index = name.removeprefix(prefix).removesuffix(".weight")
        if name.startswith(prefix) and name.endswith(".weight") and index.isdigit() and tensor.ndim == 2:
            layers.append((int(index), int(tensor.shape[0])))
    return [width for _, width in sorted(layers)]


# ---------------------------------------------------------------------------------------------
# Normalization statistics


@dataclass
class RunningStats:
    mean: np.ndarray
    var: np.ndarray
    count: float

    @classmethod
    def of(cls, rms: Any) -> RunningStats | None:
        """SB3's ``RunningMeanStd``, or its JSON data, as plain arrays (None stays None)."""
        if rms is None:
            return None
        data = rms if isinstance(rms, dict) else vars(rms)
        return cls(np.asarray(data["mean"], dtype=np.float64), np.asarray(data["var"], dtype=np.float64),
                   float(data["count"]))

    def to_json(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": self.count}


@dataclass
class Normalization:
    """VecNormalize's statistics and settings, as plain data (``obs_rms`` is None when the run
    did not normalize observations: VecNormalize then keeps none)."""

    obs_rms: RunningStats | None
    ret_rms: RunningStats | None
    norm_obs: bool = True
    norm_reward: bool = True
    clip_obs: float = 10.0
    clip_reward: float = 10.0
    gamma: float = 0.99
    epsilon: float = 1e-8

    @classmethod
    def of(cls, vecnorm: Any) -> Normalization:
        state = vars(vecnorm)  # an unpickled VecNormalize has no venv to forward missing attributes to
        return cls(RunningStats.of(state.get("obs_rms")), RunningStats.of(state.get("ret_rms")),
                   **{k: bool(state[k]) for k in NORMALIZATION_FLAGS},
                   **{k: float(state[k]) for k in NORMALIZATION_SETTINGS})

    def to_json(self) -> dict[str, Any]:
        data = {k: getattr(self, k) for k in (*NORMALIZATION_FLAGS, *NORMALIZATION_SETTINGS, "obs_rms", "ret_rms")}
        return {k: v.to_json() if isinstance(v, RunningStats) else v for k, v in data.items()}

    @classmethod
    def read(cls, path: Path) -> Normalization:
        data = agent_folder.read_json(path)
        try:
            flags = {k: data[k] for k in NORMALIZATION_FLAGS}
            numbers = {k: _setting(data[k], k, path) for k in NORMALIZATION_SETTINGS}
            obs, ret = RunningStats.of(data["obs_rms"]), RunningStats.of(data["ret_rms"])
        except (ValueError, KeyError, TypeError) as e:
            if isinstance(e, AgentFormatError):
                raise
            raise AgentFormatError(f"{path}: not a normalization file ({type(e).__name__}: {e})") from None
        if not all(isinstance(v, bool) for v in flags.values()):
            raise AgentFormatError(f"{path}: norm_obs and norm_reward must be true or false")
        if flags["norm_obs"] and obs is None:
            raise AgentFormatError(f"{path}: norm_obs is true, but obs_rms is missing")
        for name, rms in (("obs_rms", obs), ("ret_rms", ret)):
            if rms is not None and (rms.mean.shape != rms.var.shape or not (
                    np.isfinite(rms.mean).all() and np.isfinite(rms.var).all() and (rms.var >= 0).all()
                    and math.isfinite(rms.count) and rms.count >= 0)):
                raise AgentFormatError(f"{path}: {name} must hold finite mean and var (var >= 0) of one shape and a "
                                       "count >= 0")
        return cls(obs, ret, **flags, **numbers)

    def write(self, path: Path) -> None:
        agent_folder.atomic_write_text(path, json.dumps(self.to_json()) + "\n")

    def apply_to(self, vecnorm: Any) -> None:
        """Set a ``VecNormalize``'s statistics and settings to these (train.py --resume)."""
        for name in (*NORMALIZATION_FLAGS, *NORMALIZATION_SETTINGS):
            if name in NORMALIZATION_FLAGS and getattr(vecnorm, name) != getattr(self, name):
                raise AgentFormatError(f"{name} is {getattr(self, name)} in the saved statistics, "
                                       f"{getattr(vecnorm, name)} for the env")
            setattr(vecnorm, name, getattr(self, name))
        for name in ("obs_rms", "ret_rms"):
            mine, rms = getattr(self, name), vars(vecnorm).get(name)
            if mine is None or rms is None:
                continue
            if np.shape(rms.mean) != mine.mean.shape:
                raise AgentFormatError(f"{name} has shape {mine.mean.shape}, the env's {np.shape(rms.mean)}")
            rms.mean, rms.var, rms.count = mine.mean.copy(), mine.var.copy(), mine.count


NORMALIZATION_FLAGS = ("norm_obs", "norm_reward")
# The numeric settings of a normalization file: name -> (lowest, highest, whether lowest is allowed).
NORMALIZATION_SETTINGS = {"clip_obs": (0.0, math.inf, False), "clip_reward": (0.0, math.inf, False),
                          "gamma": (0.0, 1.0, True), "epsilon": (0.0, math.inf, False)}


def outside(value: Any, low: float, high: float, low_allowed: bool) -> str | None:
    """The range a number must lie in (e.g. ``> 0 and <= 1``) when ``value`` is not a finite
    number within it; None when it is."""
    number = float(value) if type(value) in (int, float) else math.nan
    if math.isfinite(number) and (low <= number if low_allowed else low < number) and number <= high:
        return None
    return f"{'>=' if low_allowed else '>'} {low:g}" + (f" and <= {high:g}" if math.isfinite(high) else "")


def _setting(value: Any, name: str, path: Path) -> float:
    """A normalization setting as a float within ``NORMALIZATION_SETTINGS``' range, else an error."""
    bounds = outside(value, *NORMALIZATION_SETTINGS[name])
    if bounds:
        raise AgentFormatError(f"{path}: {name} must be a finite number {bounds}, got {value!r}; fix the file or "
                               "write it again from the run")
    return float(value)


def _check_normalization(norm: Normalization | None, config: dict[str, Any], norm_path: Path, obs_shape: tuple,
                         source: str) -> Normalization | None:
    """``norm`` against the config: whether its run normalized observations (VecNormalize's
    default is yes; unknown without hyperparameters) and the observation's shape."""
    hp = config.get("hyperparams")
    normalize = hp.get("normalize") if isinstance(hp, dict) else None
    known = isinstance(hp, dict) and isinstance(normalize, dict | type(None))
    wanted = bool((normalize or {}).get("norm_obs", True)) if known else None
    if norm is None:
        if wanted:
            raise AgentFormatError(f"{source}: the agent was trained with observation normalization "
                                   f"(hyperparams.normalize.norm_obs), but its statistics {norm_path} are missing")
        return None
    if wanted is not None and norm.norm_obs != wanted:
        raise AgentFormatError(f"{norm_path} says norm_obs {norm.norm_obs}, {source} says {wanted}: they disagree")
    if norm.norm_obs and norm.obs_rms.mean.shape != tuple(obs_shape):
        raise AgentFormatError(f"{norm_path}: obs_rms has shape {norm.obs_rms.mean.shape}, but the agent observes "
                               f"{tuple(obs_shape)}")
    return norm


def _policy_with(model: Any, norm: Normalization | None, frame_stack: int) -> SB3Policy:
    if norm is not None and norm.norm_obs:
        return SB3Policy(model, norm.obs_rms, norm.clip_obs, norm.epsilon, frame_stack=frame_stack)
    return SB3Policy(model, frame_stack=frame_stack)


def frames(config: dict[str, Any], source: str = CONFIG_FILE) -> int:
    """The number of stacked observations an agent's config sets (``agents.frame_stack``)."""
    try:
        return frame_stack_of(config.get("hyperparams"), f"{source}: hyperparams")
    except ValueError as e:
        raise AgentFormatError(str(e)) from None


def _one_observation(shape: tuple, config: dict[str, Any]) -> tuple:
    """The shape of one observation of an agent that sees ``shape`` (its frames stacked)."""
    k = frames(config, CONFIG_FILE)
    return (shape[0] // k, *shape[1:])


# ---------------------------------------------------------------------------------------------
# Loading


def normalized_config(config: dict[str, Any], source: str | Path = CONFIG_FILE) -> dict[str, Any]:
    """``config`` with its kind as ``agent``, ``correction`` and ``plan`` (``AgentSpec.to_config``).
    A config without a kind is a direct agent (an rl-zoo3 run, a hand-written config).
    ``AgentFormatError`` names ``source`` for settings that make no agent."""
    from agents.kinds import AgentSpec

    for key in ("env_kwargs", "hyperparams"):
        if config.get(key) is not None and not isinstance(config[key], dict):
            raise AgentFormatError(f"{source}: {key} must be a JSON object, got {type(config[key]).__name__} "
                                   f"{config[key]!r:.40}; fix the file")
    out = {"agent": "direct", **config}
    try:
        spec = AgentSpec.from_config(out)
    except ValueError as e:
        raise AgentFormatError(f"{source}: {e}") from None
    return {**out, **spec.to_config()}


def agent_spec(config: dict[str, Any], source: str | Path = CONFIG_FILE) -> Any:
    """The ``agents.kinds.AgentSpec`` of a config (either layout, ``normalized_config``)."""
    from agents.kinds import AgentSpec

    return AgentSpec.from_config(normalized_config(config, source))


def load_sb3_agent(folder: str | Path, trust_pickles: bool = False
                   ) -> tuple[Any, Callable[[Any], Any] | None, dict[str, Any]]:
    """(policy, env wrapper or None, config) of an agent folder: ``config.json``, ``policy.pth``
    and ``normalization.json``, with no code from the folder run. An rl-zoo3 run folder loads
    only with ``trust_pickles=True``, with a warning; otherwise ``AgentFormatError`` says how to
    convert it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise AgentFormatError(f"{folder}: no such agent folder")
    if (folder / CONFIG_FILE).exists():
        config = agent_folder.read_config(folder / CONFIG_FILE)
        if not (folder / POLICY_FILE).exists():
            raise AgentFormatError(f"{folder}: {POLICY_FILE} is missing (the policy weights train.py writes beside "
                                   f"{CONFIG_FILE})")
        return load_model(folder / POLICY_FILE, folder / NORMALIZATION_FILE, config, folder)
    # rl-zoo3: <folder>/DDCTShift-v0.zip and <folder>/DDCTShift-v0/vecnormalize.pkl
    zips = sorted(folder.glob("*.zip"))
    if not zips:
        raise AgentFormatError(f"{folder}: not an agent folder (no {CONFIG_FILE}: neither train.py's format nor an "
                               "rl-zoo3 run folder)")
    if not trust_pickles:
        raise AgentFormatError(f"{folder}: an rl-zoo3 run folder ({zips[0].name}, no {CONFIG_FILE}) holds pickles; "
                               f"loading pickles can run arbitrary code. If you trust where {folder} comes from, "
                               f"convert it once with `python -m agents.loading convert {folder}` (or load it with "
                               "trust_pickles=True, evaluate.py --trust-pickles)")
    return _load_legacy(zips[0], folder / zips[0].stem / LEGACY_NORMALIZATION_FILE, _zoo_config(folder), folder)


def _zoo_config(folder: Path) -> dict[str, Any]:
    """An rl-zoo3 run's config: its algorithm, and the action mode it trained in: its
    hyperparameters' ``env_kwargs`` over the registered task's (``gym.make`` merges them so)."""
    from ddct_gym.env import TASK_KWARGS

    algo = folder.parent.name.lower()  # rl-zoo3 writes logs/<algo>/<env id>_<run>/
    if algo not in ALGOS:
        raise AgentFormatError(f"{folder}: an rl-zoo3 run folder must sit in a folder named after its algorithm "
                               f"({', '.join(ALGOS)}), got {folder.parent.name!r}")
    env_kwargs = {**TASK_KWARGS, **_zoo_env_kwargs(folder / "DDCTShift-v0" / "config.yml")}
    return {"algo": algo, "agent": "direct", "env_kwargs": {"action_mode": env_kwargs["action_mode"]}}


def _zoo_env_kwargs(path: Path) -> dict[str, Any]:
    """The ``env_kwargs`` of the hyperparameters rl-zoo3 saved (``config.yml``, an OrderedDict of
    pairs under a Python tag, read as data: no tag constructs an object); {} without the file."""
    import yaml

    class PairsLoader(yaml.SafeLoader):
        pass

    PairsLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
                                lambda loader, node: dict(loader.construct_sequence(node.value[0], deep=True)))
    if not path.is_file():
        return {}
    try:
        saved = yaml.load(path.read_text(), Loader=PairsLoader)
    except (OSError, yaml.YAMLError, TypeError, ValueError, IndexError) as e:
        raise AgentFormatError(f"{path}: not rl-zoo3's saved hyperparameters ({e})") from None
    env_kwargs = saved.get("env_kwargs", {}) if isinstance(saved, dict) else {}
    if not isinstance(env_kwargs, dict):
        raise AgentFormatError(f"{path}: env_kwargs must be a mapping, got {env_kwargs!r}")
    return env_kwargs


def load_model(weights: Path, norm_path: Path, config: dict[str, Any], folder: Path | None = None
               ) -> tuple[Any, Callable[[Any], Any] | None, dict[str, Any]]:
    """(policy, env wrapper or None, config) of one saved model under a run's ``config``: its
    weights (``*.pth``) and normalization statistics (``*.json``; none: the run did not normalize)."""
    weights, norm_path = Path(weights), Path(norm_path)
    source = str(Path(folder) / CONFIG_FILE) if folder is not None else CONFIG_FILE
    config = normalized_config(config, source)
    state = agent_folder.read_weights(weights)
    check_net_arch(config, state, weights, source)
    observation_space, action_space = agent_spaces(config)
    policy = build_policy(config, observation_space, action_space, source)
    load_weights(policy, weights, config, source, state)
    norm = Normalization.read(norm_path) if norm_path.exists() else None
    norm = _check_normalization(norm, config, norm_path, _one_observation(observation_space.shape, config), source)
    return _policy_with(policy, norm, frames(config, source)), agent_spec(config).wrapper(), config


def _load_legacy(model_path: Path, norm_path: Path, config: dict[str, Any], folder: Path
                 ) -> tuple[Any, Callable[[Any], Any] | None, dict[str, Any]]:
    """The pickled format: SB3's ``load`` and ``pickle.load``. Only for trusted files."""
    config = normalized_config(config, folder / CONFIG_FILE)
    warnings.warn(f"loading the pickled agent files {model_path} and {norm_path.name} (trust_pickles=True): "
                  "this runs any code they hold", UserWarning, stacklevel=3)
    model = algo_class(config["algo"]).load(model_path, device="cpu")
    norm = _read_pickled_normalization(norm_path)
    source = str(folder / CONFIG_FILE)
    norm = _check_normalization(norm, config, norm_path, _one_observation(model.observation_space.shape, config),
                                source)
    return _policy_with(model, norm, frames(config, source)), agent_spec(config).wrapper(), config


def _read_pickled_normalization(path: Path) -> Normalization | None:
    """SB3's pickled ``VecNormalize`` (None without the file). Unpickles: only for trusted files."""
    import pickle

    if not path.exists():
        return None
    with open(path, "rb") as f:
        return Normalization.of(pickle.load(f))


# ---------------------------------------------------------------------------------------------
# Saving (train.py) and converting legacy folders


def convert(folder: str | Path, delete_pickles: bool = False) -> Path:
    """Rewrite a trusted rl-zoo3 run folder into the pickle-free format (``policy.pth``,
    ``normalization.json``, ``config.json``), check that the result acts exactly as the
    pickled one, and optionally delete the pickles. Loads the pickles: only for trusted folders."""
    folder = Path(folder)
    zips = sorted(folder.glob("*.zip"))
    if (folder / CONFIG_FILE).exists() or not zips:
        raise AgentFormatError(f"{folder}: no rl-zoo3 run folder here (a model zip and no {CONFIG_FILE})")
    config, model_path = normalized_config(_zoo_config(folder), folder / CONFIG_FILE), zips[0]
    norm_path = folder / model_path.stem / LEGACY_NORMALIZATION_FILE
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        legacy_policy, _, _ = _load_legacy(model_path, norm_path, config, folder)
    model = algo_class(config["algo"]).load(model_path, device="cpu")
    hp = dict(config.get("hyperparams") or {})
    policy_kwargs = {k: v for k, v in model.policy_kwargs.items() if k != "use_sde"}
    hp["policy_kwargs"] = policy_kwargs_to_json(policy_kwargs, str(model_path))
    hp.setdefault("policy", "MlpPolicy" if type(model.policy).__module__.startswith("stable_baselines3")
                  else f"{type(model.policy).__module__}.{type(model.policy).__name__}")
    if model.use_sde:
        hp["use_sde"] = True
    norm = _read_pickled_normalization(norm_path)
    hp.setdefault("normalize", {"norm_obs": norm.norm_obs if norm else False,
                                "norm_reward": norm.norm_reward if norm else False})
    config = {**config, "hyperparams": hp, "converted_from": [model_path.name] + ([norm_path.name] if norm else [])}
    agent_folder.save_policy(model, folder / POLICY_FILE)
    if norm is not None:
        norm.write(folder / NORMALIZATION_FILE)
    agent_folder.atomic_write_text(folder / CONFIG_FILE, json.dumps(config, indent=1) + "\n")
    converted, _, _ = load_sb3_agent(folder)
    obs_space = converted.model.observation_space
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(256, *obs_space.shape)).astype(np.float32)
    obs = np.clip(obs, obs_space.low, obs_space.high).astype(np.float32)
    if not np.array_equal(legacy_policy.predict(obs)[0], converted.predict(obs)[0]):
        raise AgentFormatError(f"{folder}: the converted agent acts differently from the legacy one; "
                               "left the pickles in place")
    if delete_pickles:
        for path in (model_path, norm_path):
            path.unlink(missing_ok=True)
    return folder


def export_checkpoint(run: Path, steps: int, out: Path) -> Path:
    """Write the checkpoint of ``run`` at ``steps`` env steps as an agent folder ``out`` (new or
    empty): the run's config.json, the checkpoint's weights and normalization statistics; checked
    by loading it."""
    run, out = Path(run), Path(out)
    config_path = run / CONFIG_FILE
    if not config_path.is_file():
        raise AgentFormatError(f"{run}: not a train.py run folder (no {CONFIG_FILE})")
    config = agent_folder.read_config(config_path)
    algo = config.get("algo")
    if algo not in ALGOS:  # it names the checkpoint files: nothing else may reach outside the run
        raise AgentFormatError(f"{config_path}: algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    files = agent_folder.RunFolder(run).checkpoint(algo, steps)
    weights, norm = files.policy, files.normalization
    if not weights.is_file():
        found = agent_folder.RunFolder(run).checkpoint_steps(algo)
        raise AgentFormatError(f"{run}: no checkpoint at {steps} steps; checkpoints at {found or 'none'}")
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty; choose a new folder")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    written = [out / POLICY_FILE, out / NORMALIZATION_FILE, out / CONFIG_FILE]
    try:
        shutil.copyfile(weights, out / POLICY_FILE)
        if norm.is_file():
            shutil.copyfile(norm, out / NORMALIZATION_FILE)
        config["checkpoint"] = {"run": str(run), "steps": int(steps)}
        agent_folder.atomic_write_text(out / CONFIG_FILE, json.dumps(config, indent=1) + "\n")
        load_sb3_agent(out)
    except BaseException:  # a refused export leaves nothing behind
        for path in written:
            path.unlink(missing_ok=True)
        if created:
            out.rmdir()
        raise
    return out


