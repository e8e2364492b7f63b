"""Train a PPO or SAC shift policy on DDCTShift-v0 (native vector env, no subprocesses).

    python train.py --algo ppo --total-timesteps 2000000 --randomize --out runs/ppo
    python train.py --algo sac --residual --out runs/sac_residual
    python train.py --resume runs/ppo --total-timesteps 4000000

Writes into ``--out`` (refused when it is not empty, unless ``--overwrite`` clears it first):
``config.json`` (algorithm, residual, env kwargs, hyperparameters, seed, every flag; written at
the start with ``"finished": false``, completed at the end with timing and validation), the
agent in the pickle-free format of ``agents/loading.py`` (``policy.pth``, ``normalization.json``,
and ``training_state.pth`` for ``--resume``), SB3's own ``model.zip`` (for users of
``PPO.load``; this project never reads it), ``progress.csv`` and TensorBoard logs,
``checkpoints/`` (``<algo>_<n>_steps.pth``, ``.state.pth``, ``<algo>_vecnormalize_<n>_steps.json``
and SB3's ``<algo>_<n>_steps.zip``), and ``learning_curve.png`` (validation metrics over
training). A residual agent on a learned plan (``--residual-planner``) keeps a copy of its
planner in ``planner/``. The folder is an agent that ``evaluate.py --policy FOLDER`` evaluates.

On Ctrl-C (SIGINT), SIGTERM or an error inside training, the model and its statistics so far
are saved, ``config.json`` marks the run unfinished, and train.py exits with one line.
``--resume RUN_DIR`` continues a run from its latest checkpoint or saved model with every flag
of its ``config.json`` (a flag given that contradicts them is refused; ``--total-timesteps``,
``--torch-threads`` and ``--[no-]progress-bar`` may change), appending to its ``progress.csv``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import datetime
import json
import math
import os
import re
import shutil
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.loading import (
    ACTIVATIONS,
    ALGOS,
    CONFIG_FILE,
    NORMALIZATION_FILE,
    POLICY_FILE,
    TRAINING_STATE_FILE,
    AgentFormatError,
    Normalization,
    _algo_class,
    _atomic_write_text,
    agent_policy,
    clear_folder,
    policy_kwargs_for_sb3,
    read_config,
    read_training_state,
    residual_wrapper,
    restore_training_state,
    save_policy,
    save_training_state,
)
from agents.plan_bandit import PlanBanditVectorEnv
from agents.shaping import PeakJerkShaping
from ddct_gym.env import ACTION_MODES, RewardWeights
from ddct_gym.metrics import front_work
from ddct_gym.rollout import rollout, summarize
from ddct_gym.sb3 import SB3VecEnv
from ddct_gym.scenarios import SHIFTS, parse_shift, scenario_dicts

EPISODE_KEYS = ("friction_work", "peak_jerk", "success")
VALIDATION_SEED_BASE = 500_000_000  # disjoint from training seeds (< 5e8) and evaluation seeds (>= 1e9)
PLANNER_DIR = "planner"  # where a residual agent keeps its plan agent
PLANNER_FILES = (CONFIG_FILE, POLICY_FILE, NORMALIZATION_FILE)


AGENTS = ("scratch", "plain")


@dataclass
class Args:
    algo: str = "ppo"
    """ppo or sac"""
    agent: str = "scratch"
    """scratch: the env's own actions in the shift frame, learned from random weights with the progress
    potential and a curriculum (agents/hyperparams/<algo>_scratch.yml); plain: the env's defaults as they
    are (absolute actions, no shaping); --residual and --plan-only select the controller-in-the-loop kinds"""
    residual: bool = False
    """the policy adds a bounded correction to the paper controller's action"""
    residual_scale: float = 0.3
    """bound of the residual correction of the forces (action units)"""
    residual_throttle_share: float = 1.0 / 3.0
    """the throttle correction's bound as a share of the forces'"""
    residual_tempo: str = ""
    """'lo,hi': a fourth action sets the controller's time_scale per shift in [lo, hi] (agents/residual.py)"""
    residual_release: float = 0.0
    """> 0 (s, with --residual-tempo): a fifth action sets the controller's t_release per shift in [0, this]"""
    residual_planner: str = ""
    """a plan agent's folder (train.py --plan-only): it sets each shift's plan, the policy learns
    the correction on top; the plan ranges come from its config; a copy goes into --out/planner"""
    plan_only: bool = False
    """(with --residual-tempo) learn the plan alone, one step per shift, the controller driving it
    (agents/plan_bandit.py); --total-timesteps then counts shifts"""
    plan_mask: bool = False
    """(PPO, with --residual-tempo) the plan actions' log-probability counts only at the step that sets
    the plan (agents/plan_policy.py); the observation gets a 'plan pending' flag"""
    peak_jerk_weight: float = 0.0
    """training-only shaping: reward per m/s^3 of each shift's peak |jerk| (agents/shaping.py)"""
    over_jerk_weight: float = 0.0
    """training-only shaping: reward per m/s^3 of each shift's peak |jerk| above 10 m/s^3"""
    total_timesteps: int = 200_000
    """environment steps to train for (in total, counting a resumed run's steps)"""
    n_envs: int = 0
    """parallel sub-environments (0: from the hyperparameter file)"""
    seed: int = 1
    """training seed (sub-env i gets seed + i); must be below 5e8"""
    randomize: bool = False
    """domain randomization of mass, friction and grade"""
    shifts: str = "all"
    """comma-separated shift names, or 'all', 'up', 'down'"""
    pedal_min: float = 0.0
    pedal_max: float = 1.0
    action_mode: str = ""
    """absolute, delta or shift (default: the preset's, else absolute)"""
    reward: str = ""
    """reward weight overrides, e.g. 'time=0.002,friction_work=1.0' (fields of RewardWeights)"""
    hyperparams: str = ""
    """rl-zoo3-style YAML (default agents/hyperparams/<algo>.yml)"""
    out: str = "runs/agent"
    """the run folder; must be empty or new (see --overwrite, --resume)"""
    overwrite: bool = False
    """clear a non-empty --out first"""
    eval_freq: int = 50_000
    """environment steps between validation runs (0: never)"""
    checkpoint_freq: int = 100_000
    """environment steps between checkpoints (0: never)"""
    resume: str = ""
    """a run folder (an earlier --out) to continue, with its own flags, from its latest checkpoint or saved model"""
    progress_bar: bool = True
    torch_threads: int = 2


# Flags of one invocation, never restored by --resume; and the ones a resumed run may change.
PER_INVOCATION = ("resume", "out", "overwrite")
RUNTIME_FLAGS = ("total_timesteps", "progress_bar", "torch_threads")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, argparse's exit status
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parser(suppress: bool = False) -> argparse.ArgumentParser:
    """The command line; with ``suppress`` only the flags actually given end up in the namespace."""
    parser = _Parser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        default = argparse.SUPPRESS if suppress else f.default
        if f.type in ("bool", bool):
            parser.add_argument(_flag(f.name), action=argparse.BooleanOptionalAction, default=default)
        else:
            kind = {"int": int, "float": float, "str": str}[f.type if isinstance(f.type, str) else f.type.__name__]
            parser.add_argument(_flag(f.name), type=kind, default=default)
    return parser


def parse_args(argv: list[str] | None = None) -> Args:
    parser = _parser()
    args = Args(**vars(parser.parse_args(argv)))
    if args.resume:
        args = _restored(parser, args, vars(_parser(suppress=True).parse_args(argv)))
    _check(parser, args)
    return args


def _restored(parser: argparse.ArgumentParser, args: Args, given: dict[str, Any]) -> Args:
    """The flags of the run ``--resume`` names, from its config.json; given flags must agree."""
    run = Path(args.resume)
    if args.overwrite:
        parser.error("--resume and --overwrite exclude each other")
    if not run.is_dir():
        parser.error(f"--resume {run}: no such run folder (give the --out of the run to continue)")
    try:
        config = read_config(run / CONFIG_FILE)
    except AgentFormatError as e:
        parser.error(f"--resume: {e}")
    saved = config.get("args")
    if not isinstance(saved, dict):
        parser.error(f"--resume: {run / CONFIG_FILE} has no 'args': not a run train.py wrote")
    names = {f.name for f in dataclasses.fields(Args)}
    restored = {f.name: f.default for f in dataclasses.fields(Args)}
    restored.update({k: v for k, v in saved.items() if k in names and k not in PER_INVOCATION})
    for name, value in given.items():
        if name in PER_INVOCATION:
            continue
        if name in RUNTIME_FLAGS:
            restored[name] = value
        elif value != restored[name]:
            parser.error(f"{_flag(name)} {value!r} contradicts {run / CONFIG_FILE}, where the run has "
                         f"{restored[name]!r}: --resume continues a run with its own flags (only --total-timesteps, "
                         "--torch-threads and --[no-]progress-bar may change)")
    if "out" in given and Path(given["out"]).resolve() != run.resolve():
        parser.error(f"--out {given['out']} is not the run folder {run}: a resumed run stays in its folder")
    restored.update(resume=str(run), out=str(run), overwrite=False)
    return Args(**restored)


def _check(parser: argparse.ArgumentParser, args: Args) -> None:
    """Every flag checked up front; an error names the flag."""
    if args.algo not in ALGOS:
        parser.error(f"--algo must be one of {ALGOS}")
    if args.agent not in AGENTS:
        parser.error(f"--agent must be one of {AGENTS}")
    if args.total_timesteps <= 0:
        parser.error(f"--total-timesteps must be > 0, got {args.total_timesteps}")
    for name in ("n_envs", "eval_freq", "checkpoint_freq"):
        if getattr(args, name) < 0:
            parser.error(f"{_flag(name)} must be >= 0, got {getattr(args, name)}")
    if args.torch_threads < 1:
        parser.error(f"--torch-threads must be >= 1, got {args.torch_threads}")
    if args.residual:
        args.agent = "plain"  # the residual and plan kinds have presets of their own
    if not (math.isfinite(args.residual_scale) and 0 < args.residual_scale <= 2):
        parser.error(f"--residual-scale must be in (0, 2], got {args.residual_scale}")
    if not (math.isfinite(args.residual_throttle_share) and args.residual_throttle_share > 0):
        parser.error(f"--residual-throttle-share must be > 0, got {args.residual_throttle_share}")
    if args.residual_tempo:
        try:
            lo, hi = (float(x) for x in args.residual_tempo.split(","))
        except ValueError:
            lo = hi = math.nan
        if not args.residual or not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            parser.error("--residual-tempo takes 'lo,hi' with 0 < lo < hi, and needs --residual")
    if not (math.isfinite(args.residual_release) and args.residual_release >= 0):
        parser.error(f"--residual-release must be >= 0 s, got {args.residual_release}")
    if args.residual_release and not args.residual_tempo:
        parser.error("--residual-release needs --residual-tempo")
    if args.residual_planner and (not args.residual or args.residual_tempo or args.plan_only or args.plan_mask):
        parser.error("--residual-planner needs --residual and takes the plan ranges from the planner's config "
                     "(no --residual-tempo, --plan-only or --plan-mask)")
    if args.residual_planner and not args.resume:
        try:
            planner = read_config(Path(args.residual_planner) / CONFIG_FILE)
        except AgentFormatError as e:
            parser.error(f"--residual-planner: {e}")
        if not planner.get("plan_only"):
            parser.error(f"--residual-planner: {args.residual_planner} is not a plan agent (train.py --plan-only)")
    if args.plan_only and (not args.residual_tempo or args.plan_mask):
        parser.error("--plan-only needs --residual-tempo, and excludes --plan-mask")
    if args.plan_mask and (args.algo != "ppo" or not args.residual_tempo):
        parser.error("--plan-mask needs --algo ppo and --residual-tempo")
    if not 0 <= args.seed < VALIDATION_SEED_BASE:
        parser.error(f"--seed must be in [0, {VALIDATION_SEED_BASE}) so that training never sees evaluation seeds")
    for name in ("peak_jerk_weight", "over_jerk_weight"):
        if not (math.isfinite(getattr(args, name)) and getattr(args, name) >= 0):
            parser.error(f"{_flag(name)} must be finite and >= 0, got {getattr(args, name)}")
    try:
        shift_list(args.shifts)
    except ValueError as e:
        parser.error(f"--shifts: {e}")
    if not 0.0 <= args.pedal_min <= args.pedal_max <= 1.0:
        parser.error(f"--pedal-min and --pedal-max must satisfy 0 <= min <= max <= 1, got {args.pedal_min}, "
                     f"{args.pedal_max}")
    if args.action_mode and args.action_mode not in ACTION_MODES:
        parser.error(f"--action-mode must be one of {ACTION_MODES}, got {args.action_mode!r}")
    try:
        reward_weights(args.reward)
    except ValueError as e:
        parser.error(str(e))
    if args.hyperparams and not Path(args.hyperparams).is_file():
        parser.error(f"--hyperparams {args.hyperparams}: no such file")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} is a file, not a folder")
    if not args.resume and out.is_dir() and any(out.iterdir()) and not args.overwrite:
        parser.error(f"--out {out} is not empty: pass --resume {out} to continue that run, or --overwrite to "
                     "clear it")


def shift_list(spec: str) -> tuple[str, ...]:
    if spec == "all":
        return SHIFTS
    if spec in ("up", "down"):
        return SHIFTS[:5] if spec == "up" else SHIFTS[5:]
    names = tuple(s.strip() for s in spec.split(","))
    for name in names:
        parse_shift(name)
    return names


def _weight_values(spec: str, source: str = "--reward") -> dict[str, float]:
    known = [f.name for f in dataclasses.fields(RewardWeights)]
    values = {}
    for item in filter(None, (part.strip() for part in spec.split(","))):
        name, eq, value = (p.strip() for p in item.partition("="))
        if not eq:
            raise ValueError(f"{source}: {item!r} is not name=value (e.g. 'time=0.002,friction_work=1.0')")
        if name not in known:
            raise ValueError(f"{source}: unknown weight {name!r}; known: {', '.join(known)}")
        try:
            values[name] = float(value)
        except ValueError:
            raise ValueError(f"{source}: {name}={value!r} is not a number") from None
    return values


def reward_weights(spec: str, base: dict[str, float] | None = None) -> RewardWeights:
    """RewardWeights from 'name=value,...' overrides of ``base`` (default: the defaults);
    ``ValueError`` naming --reward for a malformed, unknown or invalid weight."""
    try:
        return RewardWeights(**{**(base or {}), **_weight_values(spec)})
    except (TypeError, ValueError) as e:
        raise ValueError(str(e) if str(e).startswith("--reward") else f"--reward: {e}") from None


# ---------------------------------------------------------------------------------------------
# Hyperparameter files


_ACTIVATION_PREFIXES = ("nn", "th.nn", "torch.nn")
_NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "epsilon")
_PRESET_ENV_KEYS = ("action_mode", "randomize", "reward_weights")


class _Activation(str):
    """An activation function named in policy_kwargs (by its torch.nn class name)."""


def parse_policy_kwargs(text: str, source: str) -> dict[str, Any]:
    """rl-zoo3's ``policy_kwargs`` expression, parsed (never evaluated) into JSON data:
    ``dict(...)`` calls with keyword arguments, ``{...}`` with string keys, lists, tuples,
    numbers, strings, booleans and None, and ``activation_fn`` as ``nn.<Name>`` (or ``th.nn.``,
    ``torch.nn.``) of ``agents.loading.ACTIVATIONS``, kept by name. Anything else is refused
    with a ``ValueError`` naming ``source``."""
    def refuse(node: ast.AST, why: str) -> ValueError:
        snippet = ast.get_source_segment(text, node) or ast.dump(node)
        return ValueError(f"{source}: policy_kwargs {text!r}: {why}: {snippet!r} (allowed: dict(...), literals, "
                          f"and activation_fn=nn.{'/'.join(ACTIVATIONS)})")

    def dotted(node: ast.AST) -> str | None:
        if isinstance(node, ast.Name):
            return node.id
        if isinstance(node, ast.Attribute):
            base = dotted(node.value)
            return f"{base}.{node.attr}" if base else None
        return None

    def value(node: ast.AST, key: str | None) -> Any:
        if isinstance(node, ast.Constant) and (node.value is None or type(node.value) in (bool, int, float, str)):
            return node.value
        if (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd)
                and isinstance(node.operand, ast.Constant) and type(node.operand.value) in (int, float)):
            return -node.operand.value if isinstance(node.op, ast.USub) else node.operand.value
        if isinstance(node, ast.List | ast.Tuple):
            return [value(e, None) for e in node.elts]
        if isinstance(node, ast.Dict):
            if not all(isinstance(k, ast.Constant) and isinstance(k.value, str) for k in node.keys):
                raise refuse(node, "dict keys must be strings")
            return {k.value: value(v, k.value) for k, v in zip(node.keys, node.values, strict=True)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
            if node.args or any(kw.arg is None for kw in node.keywords):
                raise refuse(node, "dict() takes keyword arguments only")
            return {kw.arg: value(kw.value, kw.arg) for kw in node.keywords}
        name = dotted(node)
        if name is not None:
            prefix, _, last = name.rpartition(".")
            if prefix in _ACTIVATION_PREFIXES and last in ACTIVATIONS:
                if key != "activation_fn":
                    raise refuse(node, "an activation function goes in activation_fn only")
                return _Activation(last)
            raise refuse(node, "unknown name")
        raise refuse(node, "not allowed")

    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as e:
        raise ValueError(f"{source}: policy_kwargs {text!r} is not an expression ({e.msg})") from None
    kwargs = value(tree.body, None)
    if not isinstance(kwargs, dict):
        raise ValueError(f"{source}: policy_kwargs {text!r} must be a dict(...)")
    return json.loads(json.dumps(kwargs))


def _plain(data: Any, source: str, what: str) -> Any:
    """YAML data as JSON data (numbers, strings, booleans, None, lists, string-keyed dicts)."""
    if data is None or type(data) in (bool, int, float, str):
        return data
    if isinstance(data, list):
        return [_plain(v, source, what) for v in data]
    if isinstance(data, dict) and all(isinstance(k, str) for k in data):
        return {k: _plain(v, source, what) for k, v in data.items()}
    raise ValueError(f"{source}: {what} holds {data!r}, not plain data")


def hyperparams_path(args: Args) -> Path:
    folder = Path(__file__).parent / "agents" / "hyperparams"
    residual_file = folder / f"{args.algo}_residual.yml"
    default = residual_file if args.residual and residual_file.exists() else folder / f"{args.algo}.yml"
    if args.agent == "scratch":
        default = folder / f"{args.algo}_scratch.yml"
    if args.plan_only:
        default = folder / f"{args.algo}_plan.yml"
    return Path(args.hyperparams or default)


def load_hyperparams(args: Args) -> dict[str, Any]:
    """The ``DDCTShift-v0`` section of the hyperparameter file, checked, as JSON data; a
    ``ValueError`` names the file."""
    path = hyperparams_path(args)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ValueError(f"{path}: cannot read the hyperparameter file ({e})") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("DDCTShift-v0"), dict):
        raise ValueError(f"{path}: needs a 'DDCTShift-v0:' mapping of hyperparameters")
    hp = dict(doc["DDCTShift-v0"])
    hp.pop("n_timesteps", None)
    normalize = hp.get("normalize", {})
    if isinstance(normalize, str):
        try:
            normalize = ast.literal_eval(normalize)
        except (ValueError, SyntaxError):
            raise ValueError(f"{path}: normalize {hp['normalize']!r} is not a literal dict") from None
    if not isinstance(normalize, dict) or set(normalize) - set(_NORMALIZE_KEYS):
        raise ValueError(f"{path}: normalize must be a dict with keys among {', '.join(_NORMALIZE_KEYS)}, "
                         f"got {normalize!r}")
    hp["normalize"] = _plain(normalize, str(path), "normalize")
    if isinstance(hp.get("policy_kwargs"), str):  # rl-zoo3 writes them as Python expressions
        hp["policy_kwargs"] = parse_policy_kwargs(hp["policy_kwargs"], str(path))
    elif "policy_kwargs" in hp:
        hp["policy_kwargs"] = _plain(hp["policy_kwargs"], str(path), "policy_kwargs")
        if not isinstance(hp["policy_kwargs"], dict):
            raise ValueError(f"{path}: policy_kwargs must be a dict")
    if "policy_kwargs" in hp:
        try:
            policy_kwargs_for_sb3(hp["policy_kwargs"], str(path))
        except AgentFormatError as e:
            raise ValueError(str(e)) from None
    env = hp.setdefault("env_kwargs", {})
    if not isinstance(env, dict) or set(env) - set(_PRESET_ENV_KEYS):
        raise ValueError(f"{path}: env_kwargs must be a dict with keys among {', '.join(_PRESET_ENV_KEYS)}")
    if env.get("action_mode", "absolute") not in ACTION_MODES:
        raise ValueError(f"{path}: env_kwargs.action_mode must be one of {ACTION_MODES}")
    for key in ("reward_weights",):
        if key in env:
            env[key] = _checked_weights(env[key], path, f"env_kwargs.{key}")
    if hp.get("comfort_reward_weights") is not None:
        hp["comfort_reward_weights"] = _checked_weights(hp["comfort_reward_weights"], path, "comfort_reward_weights")
    if hp.get("curriculum") is not None:
        from agents.curriculum import CURRICULA

        if hp["curriculum"] not in CURRICULA:
            raise ValueError(f"{path}: unknown curriculum {hp['curriculum']!r}; known: {', '.join(CURRICULA)}")
    if "n_envs" in hp and not (type(hp["n_envs"]) is int and hp["n_envs"] >= 1):
        raise ValueError(f"{path}: n_envs must be an integer >= 1, got {hp['n_envs']!r}")
    return hp


def _checked_weights(weights: Any, path: Path, what: str) -> dict[str, float]:
    if not isinstance(weights, dict):
        raise ValueError(f"{path}: {what} must be a mapping of RewardWeights fields")
    try:
        RewardWeights(**weights)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: {what}: {e}") from None
    return _plain(weights, str(path), what)


# ---------------------------------------------------------------------------------------------
# Validation


class Validation:
    """Runs the current policy on a fixed validation set and logs evaluate.py's metrics, and
    ``below_front``: the share of friction work the policy saves against the paper controller's
    ``time_scale`` front on the same set, read at the policy's own mean peak jerk (as
    ``evaluate.py --front`` measures it against ``ddct_gym.suites.TARGET_BELOW_FRONT``)."""

    def __init__(self, env_kwargs: dict[str, Any], wrap: Any, config: dict[str, Any]) -> None:
        self.scenarios = [{**s, "seed": VALIDATION_SEED_BASE + i}
                          for i, s in enumerate(scenario_dicts(env_kwargs["shifts"], (0.0, 0.3, 0.6, 0.9)))]
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k not in ("shifts", "pedal_range")}
        self.wrap = wrap
        self.config = config
        self._front: tuple[np.ndarray, np.ndarray] | None = None

    def front(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean peak jerk, mean friction work) of the controller's time_scale settings here."""
        if self._front is None:
            from baselines.rollout import controller_front

            self._front = controller_front(self.scenarios, self.env_kwargs)
        return self._front

    def __call__(self, model: Any, vecnorm: Any) -> dict[str, float]:
        obs_rms = vecnorm.obs_rms if vecnorm.norm_obs else None
        policy = agent_policy(model, self.config, obs_rms, vecnorm.clip_obs, vecnorm.epsilon)
        metrics = summarize(rollout(policy, self.scenarios, self.env_kwargs, wrap=self.wrap))
        at = front_work(metrics["peak_jerk_mean"], *self.front())
        return {**metrics, "below_front": 1.0 - metrics["friction_work_mean"] / at}


# ---------------------------------------------------------------------------------------------
# Saving and resuming


def checkpoint_paths(folder: Path, algo: str, steps: int) -> dict[str, Path]:
    """A checkpoint's files: SB3's names for the zip (as agents.front_curve lists them), and
    the pickle-free files agents.loading.load_model reads beside them."""
    stem = folder / f"{algo}_{steps}_steps"
    return {"policy": stem.with_suffix(".pth"), "state": stem.with_suffix(".state.pth"),
            "normalization": folder / f"{algo}_vecnormalize_{steps}_steps.json", "sb3": stem.with_suffix(".zip")}


def run_paths(out: Path) -> dict[str, Path]:
    return {"policy": out / POLICY_FILE, "state": out / TRAINING_STATE_FILE,
            "normalization": out / NORMALIZATION_FILE, "sb3": out / "model.zip"}


def save_agent(model: Any, vecnorm: Any, paths: dict[str, Path], **extra: int) -> None:
    """Policy weights, normalization statistics and training state (pickle-free), then SB3's zip."""
    save_policy(model, paths["policy"])
    Normalization.of(vecnorm).write(paths["normalization"])
    save_training_state(model, paths["state"], **extra)
    model.save(paths["sb3"])


def latest_save(run: Path, algo: str) -> tuple[int, dict[str, Path], dict[str, Any]] | None:
    """(steps, files, training state) of the run's latest pickle-free save: its checkpoints and
    the model saved at its end (or interruption); None if there is none."""
    found: list[tuple[int, int, dict[str, Path]]] = []
    for policy in (run / "checkpoints").glob(f"{algo}_*_steps.pth"):
        match = re.fullmatch(rf"{re.escape(algo)}_(\d+)_steps", policy.stem)
        if match:
            found.append((int(match.group(1)), 0, checkpoint_paths(run / "checkpoints", algo, int(match.group(1)))))
    final = run_paths(run)
    if final["policy"].exists() and final["state"].exists():
        found.append((read_training_state(final["state"])["num_timesteps"], 1, final))
    found = [f for f in found if f[2]["policy"].exists() and f[2]["state"].exists()]
    if not found:
        return None
    steps, _, paths = max(found, key=lambda f: (f[0], f[1]))
    return steps, paths, read_training_state(paths["state"])


def _csv_log(path: Path) -> Any:
    """SB3's CSV log; an existing ``progress.csv`` is appended to (its header's columns kept), not truncated."""
    from stable_baselines3.common.logger import CSVOutputFormat

    if not (path.exists() and path.stat().st_size):
        return CSVOutputFormat(str(path))
    writer = CSVOutputFormat.__new__(CSVOutputFormat)
    writer.file = open(path, "r+")  # noqa: SIM115 - the logger closes it
    header = writer.file.readline().rstrip("\n")
    writer.keys = header.split(",") if header else []
    writer.separator, writer.quotechar = ",", '"'
    writer.file.seek(0, os.SEEK_END)
    return writer


def make_logger(out: Path) -> Any:
    from stable_baselines3.common.logger import Logger, make_output_format

    formats = [make_output_format("stdout", str(out)), _csv_log(out / "progress.csv"),
               make_output_format("tensorboard", str(out))]
    return Logger(folder=str(out), output_formats=formats)


class Interrupted(BaseException):
    """SIGINT or SIGTERM during training (a BaseException: no library's ``except Exception`` eats it)."""

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


def _interrupt(signum: int, frame: Any) -> None:
    raise Interrupted(signal.Signals(signum).name)


def _fail(message: str) -> None:
    print(f"train.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _json_data(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def write_config(out: Path, config: dict[str, Any]) -> None:
    _atomic_write_text(out / CONFIG_FILE, json.dumps(config, indent=1, default=str) + "\n")


# Keys of config.json that a resumed run must reproduce from its flags (else the files changed).
_REPRODUCED = ("algo", "residual", "residual_scale", "residual_throttle_share", "residual_tempo", "residual_release",
               "residual_plan_flag", "plan_only", "env_kwargs", "hyperparams", "shaping", "agent", "curriculum",
               "comfort_reward_weights", "seed")


# ---------------------------------------------------------------------------------------------
# Training


def main(argv: list[str] | None = None) -> None:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    args = parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    command = " ".join(["python", "train.py", *(argv if argv is not None else sys.argv[1:])])
    try:
        hp = load_hyperparams(args)
    except ValueError as e:
        _fail(str(e))
    hp_path = hyperparams_path(args)
    n_envs = args.n_envs or int(hp.pop("n_envs", 16))
    hp.pop("n_envs", None)
    normalize = hp.pop("normalize")
    policy_name = hp.pop("policy", "MlpPolicy")
    policy: Any = policy_name
    if args.plan_mask:
        from agents.plan_policy import PlanMaskedPolicy

        policy, policy_name = PlanMaskedPolicy, "agents.plan_policy.PlanMaskedPolicy"
        hp["policy_kwargs"] = {**hp.get("policy_kwargs", {}), "n_plan": 1 + bool(args.residual_release)}
    if args.algo == "ppo" and "n_steps" in hp:  # a minibatch no larger than one rollout
        hp["batch_size"] = min(int(hp.get("batch_size", 64)), int(hp["n_steps"]) * n_envs)
    preset = dict(hp.pop("env_kwargs"))
    comfort_weights = hp.pop("comfort_reward_weights", None)
    curriculum_name = hp.pop("curriculum", None)
    env_kwargs = {"shifts": shift_list(args.shifts), "pedal_range": (args.pedal_min, args.pedal_max),
                  "randomize": args.randomize or bool(preset.get("randomize", False)),
                  "action_mode": args.action_mode or preset.get("action_mode", "absolute")}
    try:
        env_kwargs["reward_weights"] = reward_weights(args.reward, preset.get("reward_weights"))
    except ValueError as e:
        _fail(str(e))

    # Environment: native vector env -> (residual) -> SB3 adapter -> monitor -> normalization.
    venv = gym.make_vec("DDCTShift-v0", num_envs=n_envs, **env_kwargs)
    curriculum = None
    if curriculum_name:
        from agents.curriculum import CURRICULA, make_callback

        comfort = dataclasses.replace(env_kwargs["reward_weights"], **(comfort_weights or {}))
        curriculum = make_callback(CURRICULA[curriculum_name], env_kwargs["reward_weights"], comfort)
    config = {"algo": args.algo, "residual": args.residual, "residual_scale": args.residual_scale,
              "residual_throttle_share": args.residual_throttle_share,
              "residual_tempo": [float(x) for x in args.residual_tempo.split(",")] if args.residual_tempo else None,
              "residual_release": args.residual_release or None,
              "residual_plan_flag": args.plan_mask, "plan_only": args.plan_only,
              "env_kwargs": {**env_kwargs, "shifts": list(env_kwargs["shifts"]),
                             "pedal_range": list(env_kwargs["pedal_range"]),
                             "reward_weights": dataclasses.asdict(env_kwargs.get("reward_weights", RewardWeights()))},
              "hyperparams": {**hp, "policy": policy_name, "normalize": normalize, "n_envs": n_envs},
              "hyperparams_file": str(hp_path),
              "shaping": {"peak_jerk_weight": args.peak_jerk_weight, "over_jerk_weight": args.over_jerk_weight},
              "agent": args.agent, "curriculum": curriculum_name, "comfort_reward_weights": comfort_weights,
              "seed": args.seed, "args": dataclasses.asdict(args), "command": command}
    wrap_config, wrap_folder = config, out
    if args.residual_planner:
        source = out / PLANNER_DIR if args.resume else Path(args.residual_planner)
        try:
            planner_config = read_config(source / CONFIG_FILE)
        except AgentFormatError as e:
            _fail(f"--residual-planner: {e}")
        config.update(residual_planner=PLANNER_DIR, residual_planner_source=str(args.residual_planner),
                      residual_tempo=planner_config["residual_tempo"],
                      residual_release=planner_config["residual_release"])
        # The planner acts from where it is now; the agent folder gets its copy below.
        wrap_config, wrap_folder = {**config, "residual_planner": source.resolve().name}, source.resolve().parent
    try:
        wrap = residual_wrapper(wrap_config, wrap_folder)
    except AgentFormatError as e:
        _fail(f"--residual-planner: {e}")
    if wrap is not None:
        venv = wrap(venv)
    if args.peak_jerk_weight or args.over_jerk_weight:
        venv = PeakJerkShaping(venv, args.peak_jerk_weight, args.over_jerk_weight)
    if args.plan_only:
        venv = PlanBanditVectorEnv(venv)
    adapter = SB3VecEnv(venv, final_info_keys=(*EPISODE_KEYS, "shift_duration"))
    env_seconds = 0.0
    step_wait = adapter.step_wait

    def timed_step_wait() -> Any:
        nonlocal env_seconds
        t0 = time.perf_counter()
        result = step_wait()
        env_seconds += time.perf_counter() - t0
        return result

    adapter.step_wait = timed_step_wait
    adapter.seed(args.seed)
    monitored = VecMonitor(adapter, info_keywords=EPISODE_KEYS)
    vecnorm = VecNormalize(monitored, gamma=hp.get("gamma", 0.99), **normalize)
    sb3_hp = {**hp, **({"policy_kwargs": policy_kwargs_for_sb3(hp["policy_kwargs"])} if "policy_kwargs" in hp else {})}
    try:
        model = _algo_class(args.algo)(policy, vecnorm, seed=args.seed, device="cpu", verbose=0, **sb3_hp)
    except (TypeError, ValueError) as e:
        _fail(f"{hp_path}: {args.algo.upper()} does not take these hyperparameters ({e})")

    if args.resume:
        stored = read_config(out / CONFIG_FILE)
        differ = [k for k in _REPRODUCED if k in stored and _json_data(stored[k]) != _json_data(config[k])]
        if differ:
            _fail(f"--resume {out}: the run's settings no longer follow from its flags ({', '.join(differ)} differ "
                  f"from {out / CONFIG_FILE}; did {stored.get('hyperparams_file', 'its hyperparameter file')} change?)")
        save = latest_save(out, args.algo)
        if save is None:
            _fail(f"--resume {out}: no saved model or checkpoint to continue from ({POLICY_FILE} with "
                  f"{TRAINING_STATE_FILE}, or checkpoints/{args.algo}_<n>_steps.pth with .state.pth)")
        start_steps, paths, state = save
        if args.total_timesteps <= start_steps:
            _fail(f"--total-timesteps {args.total_timesteps} is not above the {start_steps} steps the run has taken: "
                  "nothing to continue (pass a larger --total-timesteps)")
        try:
            restore_training_state(model, paths["policy"], state)
            Normalization.read(paths["normalization"]).apply_to(vecnorm)
        except (AgentFormatError, ValueError, KeyError, RuntimeError) as e:
            _fail(f"--resume {out}: cannot restore {paths['policy'].name}: {e}")
        if curriculum is not None:
            stage = int(state.get("extra", {}).get("curriculum_stage", 0))
            curriculum.schedule.index = min(max(stage, 0), len(curriculum.schedule.stages) - 1)
        config = {**stored, "args": {**stored.get("args", {}), **{k: getattr(args, k) for k in RUNTIME_FLAGS}}}
        print(f"resumed {out} from {paths['policy'].relative_to(out)} at {start_steps} steps")
    else:
        if args.overwrite and out.is_dir() and any(out.iterdir()):
            keep = (hp_path, *([Path(args.residual_planner)] if args.residual_planner else []))
            try:
                clear_folder(out, "--out", keep=keep)
            except ValueError as e:
                _fail(str(e))
        out.mkdir(parents=True, exist_ok=True)
        if args.residual_planner:
            (out / PLANNER_DIR).mkdir()
            for name in PLANNER_FILES:
                if (Path(args.residual_planner) / name).exists():
                    shutil.copy2(Path(args.residual_planner) / name, out / PLANNER_DIR / name)
        start_steps = 0
    session = {"command": command, "started": _now(), "start_steps": start_steps, "status": "running"}
    config.update(finished=False, status="running", sessions=[*config.get("sessions", []), session])
    write_config(out, config)
    model.set_logger(make_logger(out))

    validation = Validation(env_kwargs, wrap, config)

    class ValidationCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = model.num_timesteps + args.eval_freq if args.eval_freq else None

        def _on_step(self) -> bool:
            if self.next_at is not None and self.num_timesteps >= self.next_at:
                self.next_at += args.eval_freq
                for k, v in validation(self.model, vecnorm).items():
                    self.logger.record(f"validation/{k}", v)
            return True

    def extra() -> dict[str, int]:
        return {"curriculum_stage": curriculum.schedule.index} if curriculum is not None else {}

    class CheckpointCallback(BaseCallback):
        def __init__(self, every: int) -> None:
            super().__init__()
            self.every = every

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                (out / "checkpoints").mkdir(exist_ok=True)
                save_agent(self.model, vecnorm, checkpoint_paths(out / "checkpoints", args.algo, self.num_timesteps),
                           **extra())
            return True

    callbacks: list[BaseCallback] = [ValidationCallback(), *([curriculum] if curriculum else [])]
    if args.checkpoint_freq:
        callbacks.append(CheckpointCallback(max(args.checkpoint_freq // n_envs, 1)))

    handlers: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    stopped: tuple[str, int, str] | None = None  # (what, exit status, detail)
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=args.total_timesteps - start_steps, callback=CallbackList(callbacks),
                    progress_bar=args.progress_bar, reset_num_timesteps=not args.resume)
    except Interrupted as e:
        stopped = (e.signame, 128 + int(getattr(signal, e.signame)), "")
    except KeyboardInterrupt:
        stopped = ("SIGINT", 130, "")
    except Exception as e:
        stopped = ("error", 1, f"{type(e).__name__}: {e}")
        (out / "traceback.txt").write_text(traceback.format_exc())
    finally:
        for s in handlers:  # no second interruption while saving
            signal.signal(s, signal.SIG_IGN)
    try:
        wall = time.perf_counter() - t0
        steps = model.num_timesteps - start_steps
        save_agent(model, vecnorm, run_paths(out), **extra())
        final = validation(model, vecnorm) if args.eval_freq and stopped is None else {}
        config["timing"] = {"steps": int(steps), "wall_s": wall, "steps_per_s": steps / max(wall, 1e-9),
                            "env_s": env_seconds, "env_share": env_seconds / max(wall, 1e-9),
                            "total_timesteps": int(model.num_timesteps)}
        status = "finished" if stopped is None else ("failed" if stopped[0] == "error" else "interrupted")
        session.update(status=status, ended=_now(), steps=int(steps), wall_s=wall)
        config.update(finished=stopped is None, status=status)
        if stopped is None:
            config["validation"] = final
            config.pop("interruption", None)
        else:
            config["interruption"] = {"by": stopped[0], "at_steps": int(model.num_timesteps), "error": stopped[2]}
        write_config(out, config)
        model.logger.close()
        try:
            plot_learning_curve(out)
        except Exception as e:
            print(f"train.py: learning_curve.png not drawn ({type(e).__name__}: {e})", file=sys.stderr)
    finally:
        for s, previous in handlers.items():
            signal.signal(s, previous)
    if stopped is not None:
        what = f"interrupted by {stopped[0]}" if stopped[0] != "error" else \
            f"training failed ({stopped[2]}; traceback in {out / 'traceback.txt'})"
        print(f"train.py: {what} at {model.num_timesteps} steps; saved the model to {out}, unfinished; continue with "
              f"python train.py --resume {out}", file=sys.stderr)
        raise SystemExit(stopped[1])
    print(f"trained {steps} steps in {wall:.0f} s ({steps / max(wall, 1e-9):.0f} steps/s, "
          f"env {100 * env_seconds / max(wall, 1e-9):.0f} % of the time); wrote {out}")
    if final:
        print("validation:", json.dumps({k: round(v, 3) for k, v in final.items()}))


def plot_learning_curve(out: Path) -> None:
    from agents.curves import plot

    plot([out], out / "learning_curve.png")


if __name__ == "__main__":
    main()
