"""Train a PPO or SAC shift policy on DDCTShift-v0 (native vector env, no subprocesses).

    python train.py --algo ppo --total-timesteps 2000000 --out runs/ppo
    python train.py --agent plan --total-timesteps 300000 --out runs/plan
    python train.py --algo sac --agent residual --out runs/sac_residual
    python train.py --resume runs/ppo --total-timesteps 4000000
    python train.py --recipe agents/recipes/ppo_realistic.yml --out runs/ppo_realistic

``--agent`` is the agent kind (``agents/kinds.py``): ``scratch`` (the default), ``plain``,
``residual``, ``plan`` or ``plan+residual``. Each kind has its preset,
``agents/hyperparams/<algo>_<kind>.yml`` (``plain``: ``<algo>.yml``; ``plan+residual``:
``<algo>_plan_residual.yml``): SB3's hyperparameters, the env arguments with the reward
weights, and the kind's settings (``correction``: the correction's bounds; ``plan``: the tempo
range and release time; ``shaping``: the training-only peak-jerk shaping). Flags override them.

Writes into ``--out`` (refused when it is not empty, unless ``--overwrite`` clears it first):
``config.json`` (algorithm, agent kind and its settings, env kwargs, hyperparameters, seed, every flag; written at
the start with ``"finished": false``, completed at the end with timing and validation), the
agent in the pickle-free format of ``agents/loading.py`` (``policy.pth``, ``normalization.json``,
and ``training_state.pth`` for ``--resume``), SB3's own ``model.zip`` (for users of
``PPO.load``; this project never reads it), ``progress.csv`` and TensorBoard logs,
``checkpoints/`` (``<algo>_<n>_steps.pth``, ``.state.pth``, ``<algo>_vecnormalize_<n>_steps.json``
and SB3's ``<algo>_<n>_steps.zip``), and ``learning_curve.png`` (validation metrics over
training). The folder is an agent that ``evaluate.py --policy FOLDER`` evaluates.

On Ctrl-C (SIGINT), SIGTERM or an error inside training, the model and its statistics so far
are saved, ``config.json`` marks the run unfinished, and train.py exits with one line.
``--resume RUN_DIR`` continues a run from its latest checkpoint or saved model with every flag
of its ``config.json`` (a flag given that contradicts them is refused; ``--total-timesteps``,
``--torch-threads`` and ``--[no-]progress-bar`` may change), appending to its ``progress.csv``
(rows logged after the save it continues from move to ``progress.trimmed.csv``).

``--recipe FILE --out OUT`` runs a training recipe (``agents/recipe.py``): several runs in
order, each from an earlier one's agent, and the agent they make, in ``OUT/agent``.
"""

from __future__ import annotations

import argparse
import ast
import csv
import dataclasses
import datetime
import functools
import json
import math
import os
import re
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
from stable_baselines3.common.vec_env import VecEnvWrapper

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.kinds import KINDS, AgentSpec
from agents.loading import (
    ACTIVATIONS,
    ALGOS,
    CONFIG_FILE,
    NORMALIZATION_FILE,
    POLICY_FILE,
    TRAINING_STATE_FILE,
    AgentFormatError,
    Normalization,
    SB3Policy,
    agent_spec,
    algo_class,
    atomic_write_text,
    check_clearable,
    check_out_folder,
    clear_folder,
    load_weights,
    normalized_config,
    policy_kwargs_for_sb3,
    read_config,
    read_training_state,
    read_yaml,
    restore_training_state,
    save_policy,
    save_training_state,
)
from agents.plan import PlanSpace
from agents.residual import THROTTLE_SHARE, Correction
from agents.shaping import PeakJerkShaping
from ddct_gym import suites
from ddct_gym.env import ACTION_MODES, COMFORT_JERK, TASK_KWARGS, WIDE, RewardWeights, randomize_argument
from ddct_gym.metrics import front_work
from ddct_gym.rollout import rollout, summarize, summarize_groups
from ddct_gym.sb3 import SB3VecEnv
from ddct_gym.scenarios import MAX_SPEED_SPREAD, REALISTIC, SHIFTS, ScenarioDistribution, parse_shift

EPISODE_KEYS = ("friction_work", "peak_jerk", "success")
DEFAULT_TIMESTEPS = 200_000  # a run's steps when neither the flag nor the hyperparameter file gives them
VALIDATION_SEED_BASE = 500_000_000  # disjoint from training seeds (< 5e8) and evaluation seeds (>= 1e9)
# env arguments that only shape which training scenarios are drawn: validation runs fixed scenarios without them
DISTRIBUTION_KEYS = ("shifts", "pedal_range", "power_off_share", "speed_spread", "replay_hard", "randomize")
# Flags train.py does not take, and what does their job.
NOT_FLAGS = {"--residual": "--agent residual or --agent plan+residual",
             "--residual-tempo": "--agent plan+residual (or plan) with --tempo-range LO,HI",
             "--residual-release": "--release-max S", "--plan-only": "--agent plan",
             "--plan-mask": "--agent plan", "--residual-planner": "--agent plan+residual"}


@dataclass
class Args:
    algo: str = "ppo"
    """ppo or sac"""
    agent: str = "scratch"
    """the agent kind (agents/kinds.py): scratch (the env's own actions in the shift frame, from random
    weights, with the progress potential and a curriculum), plain (the env's defaults), residual (a
    correction of the paper controller's action), plan (the controller's plan per shift, one step per
    shift), plan+residual (the plan and a correction, 10 ms steps); its preset is
    agents/hyperparams/<algo>_<kind>.yml"""
    residual_scale: float | None = None
    """(kinds with a correction) bound of the correction of the forces, action units (default: the preset's)"""
    residual_throttle_share: float | None = None
    """(kinds with a correction) the throttle correction's bound as a share of the forces' (default: the
    preset's, else 1/3)"""
    tempo_range: str = ""
    """(kinds with a plan) 'lo,hi': the plan's tempo action sets the controller's time_scale per shift,
    log-uniformly in [lo, hi] (default: the preset's)"""
    release_max: float | None = None
    """(kinds with a plan) s: the plan's release action sets the controller's t_release per shift in
    [0, this]; 0: no release action (default: the preset's)"""
    peak_jerk_weight: float | None = None
    """training-only shaping: reward per m/s^3 of each shift's peak |jerk| (agents/shaping.py; default:
    the preset's, else 0)"""
    over_jerk_weight: float | None = None
    """training-only shaping: reward per m/s^3 of each shift's peak |jerk| above 10 m/s^3 (default: the
    preset's, else 0)"""
    total_timesteps: int = 0
    """environment steps to train for (in total, counting a resumed run's steps); 0: the
    hyperparameter file's n_timesteps (200,000 where it has none)"""
    n_envs: int = 0
    """parallel sub-environments (0: from the hyperparameter file)"""
    seed: int = 1
    """training seed (sub-env i gets seed + i); must be below 5e8"""
    randomize: bool = False
    """domain randomization of mass, friction and grade"""
    randomization: str = ""
    """ranges of the randomized scenarios: default (robust's) or wide (robust_wide's: every factor of
    Randomization.wide()); implies --randomize (default: the preset's)"""
    shifts: str = "all"
    """comma-separated shift names, or 'all', 'up', 'down'"""
    pedal_min: float = 0.0
    pedal_max: float = 1.0
    """the pedal range of the training scenarios (a curriculum's stages stay within it)"""
    power_off_share: float = 0.0
    """the share of training scenarios with the pedal released (0 exactly), the rest within the range"""
    speed_spread: float = 0.0
    """the training scenarios' speed at the shift command: the schedule's times a factor uniform in
    [1 - spread, 1 + spread] (0: the schedule's; shifts as cars meet them: 0.1)"""
    replay_hard: float = 0.0
    """the share of autoresets that start again a recent shift that failed or peaked above the reward's
    comfort_jerk (hard-shift replay; 0: off)"""
    action_mode: str = ""
    """absolute, delta or shift (default: the preset's, else absolute)"""
    reward: str = ""
    """reward weight overrides, e.g. 'time=0.002,friction_work=1.0' (fields of RewardWeights)"""
    hyperparams: str = ""
    """rl-zoo3-style YAML (default: the kind's preset, agents/hyperparams/<algo>_<kind>.yml)"""
    out: str = "runs/agent"
    """the run folder; must be empty or new (see --overwrite, --resume)"""
    overwrite: bool = False
    """clear a non-empty --out first"""
    eval_freq: int = 50_000
    """environment steps between validation runs (0: never)"""
    checkpoint_freq: int = 100_000
    """environment steps between checkpoints (0: never)"""
    init_from: str = ""
    """an agent folder (train.py's format, same algo, kind and network) whose policy weights and
    normalization statistics start this run: fine-tuning, with a fresh optimizer and step count"""
    init_log_std: float | None = None
    """(ppo, with --init-from) the policy's log standard deviation, every action, after loading the
    weights: a fine-tune explores again where training had narrowed the noise (default: as loaded)"""
    start_stage: str = ""
    """the curriculum stage to start in, by name (default: the first)"""
    resume: str = ""
    """a run folder (an earlier --out) to continue, with its own flags, from its latest checkpoint or saved model"""
    progress_bar: bool = True
    torch_threads: int = 2


# Flags of one invocation, never restored by --resume; and the ones a resumed run may change.
PER_INVOCATION = ("resume", "out", "overwrite", "init_from", "start_stage")
RUNTIME_FLAGS = ("total_timesteps", "progress_bar", "torch_threads")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, argparse's exit status
        self.exit(2, f"{self.prog}: error: {message}\n")


_FLAG_TYPES = {"int": int, "float": float, "str": str, "float | None": float}


def _parser(suppress: bool = False) -> argparse.ArgumentParser:
    """The command line; with ``suppress`` only the flags actually given end up in the namespace."""
    parser = _Parser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                     allow_abbrev=False)
    for f in dataclasses.fields(Args):
        default = argparse.SUPPRESS if suppress else f.default
        if f.type in ("bool", bool):
            parser.add_argument(_flag(f.name), action=argparse.BooleanOptionalAction, default=default)
        else:
            parser.add_argument(_flag(f.name), type=_FLAG_TYPES[str(f.type)], default=default)
    return parser


def parse_args(argv: list[str] | None = None) -> Args:
    parser = _parser()
    for given in sys.argv[1:] if argv is None else argv:
        name = given.partition("=")[0]
        if name in NOT_FLAGS:
            parser.error(f"{name} is not a flag of train.py: the agent kinds are chosen with --agent; use "
                         f"{NOT_FLAGS[name]}")
    args = Args(**vars(parser.parse_args(argv)))
    if args.resume and (args.init_from or args.start_stage):
        parser.error("--resume continues a run where it stopped: --init-from and --start-stage start new runs only")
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
    for f in dataclasses.fields(Args):
        if not _of_flag_type(restored[f.name], str(f.type)):
            parser.error(f"--resume: {run / CONFIG_FILE}: args.{f.name} is {restored[f.name]!r}, not {f.type}: the "
                         "file was edited; restore the value train.py wrote")
    try:
        spec = agent_spec(config, run / CONFIG_FILE)
    except AgentFormatError as e:
        parser.error(f"--resume: {e}")
    restored["agent"] = spec.kind
    if "tempo_range" not in saved:  # a run recorded with the flag-style kind keys: its settings as flags
        restored.update(_kind_flags(spec))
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


def _of_flag_type(value: Any, kind: str) -> bool:
    """Whether a value from config.json's args is of its flag's type (``Args``' annotation)."""
    number = type(value) in (int, float) and math.isfinite(value)
    return {"bool": type(value) is bool, "int": type(value) is int, "str": type(value) is str,
            "float": number, "float | None": value is None or number}[kind]


def _kind_flags(spec: AgentSpec) -> dict[str, Any]:
    """The flags that give an agent spec its settings."""
    flags: dict[str, Any] = {}
    if spec.correction is not None:
        flags.update(residual_scale=spec.correction.scale, residual_throttle_share=spec.correction.throttle_share)
    if spec.plan is not None:
        flags.update(tempo_range=",".join(repr(x) for x in spec.plan.tempo_range),
                     release_max=spec.plan.release_max or 0.0)
    return flags


def tempo_range(spec: str) -> tuple[float, float]:
    """'lo,hi' as (lo, hi) with 0 < lo < hi; ``ValueError`` otherwise."""
    try:
        lo, hi = (float(x) for x in spec.split(","))
    except ValueError:
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"--tempo-range takes 'lo,hi' with 0 < lo < hi, got {spec!r}")
    return lo, hi


def _check(parser: argparse.ArgumentParser, args: Args) -> None:
    """Every flag checked up front; an error names the flag."""
    if args.algo not in ALGOS:
        parser.error(f"--algo must be one of {ALGOS}")
    if args.agent not in KINDS:
        parser.error(f"--agent must be one of {', '.join(KINDS)}, got {args.agent!r}")
    kind = KINDS[args.agent]
    if args.total_timesteps < 0:
        parser.error(f"--total-timesteps must be > 0, got {args.total_timesteps} (or 0 for the hyperparameter file's "
                     "n_timesteps)")
    for name in ("n_envs", "eval_freq", "checkpoint_freq"):
        if getattr(args, name) < 0:
            parser.error(f"{_flag(name)} must be >= 0, got {getattr(args, name)}")
    if args.torch_threads < 1:
        parser.error(f"--torch-threads must be >= 1, got {args.torch_threads}")
    with_correction = ", ".join(k for k, v in KINDS.items() if v.correction)
    with_plan = ", ".join(k for k, v in KINDS.items() if v.plan)
    for name, needs, kinds in (("residual_scale", kind.correction, with_correction),
                               ("residual_throttle_share", kind.correction, with_correction),
                               ("tempo_range", kind.plan, with_plan), ("release_max", kind.plan, with_plan)):
        if getattr(args, name) not in (None, "") and not needs:
            parser.error(f"{_flag(name)} applies to the agent kinds {kinds}, not to --agent {args.agent}")
    if args.residual_scale is not None and not (math.isfinite(args.residual_scale) and 0 < args.residual_scale <= 2):
        parser.error(f"--residual-scale must be in (0, 2], got {args.residual_scale}")
    if args.residual_throttle_share is not None and not (math.isfinite(args.residual_throttle_share)
                                                         and args.residual_throttle_share > 0):
        parser.error(f"--residual-throttle-share must be > 0, got {args.residual_throttle_share}")
    if args.tempo_range:
        try:
            tempo_range(args.tempo_range)
        except ValueError as e:
            parser.error(str(e))
    if args.release_max is not None and not (math.isfinite(args.release_max) and args.release_max >= 0):
        parser.error(f"--release-max must be >= 0 s, got {args.release_max}")
    if not 0 <= args.seed < VALIDATION_SEED_BASE:
        parser.error(f"--seed must be in [0, {VALIDATION_SEED_BASE}) so that training never sees evaluation seeds")
    for name in ("peak_jerk_weight", "over_jerk_weight"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            parser.error(f"{_flag(name)} must be finite and >= 0, got {value}")
    try:
        shift_list(args.shifts)
    except ValueError as e:
        parser.error(f"--shifts: {e}")
    if not 0.0 <= args.pedal_min <= args.pedal_max <= 1.0:
        parser.error(f"--pedal-min and --pedal-max must satisfy 0 <= min <= max <= 1, got {args.pedal_min}, "
                     f"{args.pedal_max}")
    for name, high in (("power_off_share", 1.0), ("replay_hard", 1.0), ("speed_spread", MAX_SPEED_SPREAD)):
        value = getattr(args, name)
        if not (math.isfinite(value) and 0.0 <= value <= high):
            parser.error(f"{_flag(name)} must be in [0, {high:g}], got {value}")
    if args.randomization not in ("", "default", "wide"):
        parser.error(f"--randomization must be default or wide, got {args.randomization!r}")
    if args.init_from and not (Path(args.init_from) / CONFIG_FILE).is_file():
        parser.error(f"--init-from {args.init_from}: not an agent folder (no {CONFIG_FILE})")
    if args.init_log_std is not None and not (args.init_from and args.algo == "ppo"
                                              and math.isfinite(args.init_log_std) and -5 <= args.init_log_std <= 1):
        parser.error(f"--init-log-std applies to ppo with --init-from, a number in [-5, 1]; got {args.init_log_std}")
    if args.action_mode and args.action_mode not in ACTION_MODES:
        parser.error(f"--action-mode must be one of {ACTION_MODES}, got {args.action_mode!r}")
    try:
        reward_weights(args.reward)
    except ValueError as e:
        parser.error(str(e))
    if args.hyperparams and not Path(args.hyperparams).is_file():
        parser.error(f"--hyperparams {args.hyperparams}: no such file")
    out = Path(args.out)
    try:
        check_out_folder(out, "--out")
        if not args.resume and out.is_dir() and any(out.iterdir()) and args.overwrite:
            check_clearable(out, "--out", keep=inputs_of(args))
    except ValueError as e:
        parser.error(str(e))
    if not args.resume and out.is_dir() and any(out.iterdir()) and not args.overwrite:
        parser.error(f"--out {out} is not empty: pass --resume {out} to continue that run, or --overwrite to "
                     "clear it")


def inputs_of(args: Args) -> tuple[Path, ...]:
    """The files and folders a run reads, which clearing its --out must never delete."""
    named = (args.hyperparams, args.init_from, args.resume)
    return (hyperparams_path(args), *(Path(p) for p in named if p))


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
# The kind's settings a preset may hold, beside SB3's hyperparameters: section -> its keys.
_PRESET_SECTIONS = {"correction": ("scale", "throttle_share"), "plan": ("tempo_range", "release_max"),
                    "shaping": ("peak_jerk_weight", "over_jerk_weight")}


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


HYPERPARAMS_DIR = Path(__file__).parent / "agents" / "hyperparams"


def preset_path(algo: str, agent: str) -> Path:
    """The preset of an agent kind: agents/hyperparams/<algo><kind's preset>.yml."""
    return HYPERPARAMS_DIR / f"{algo}{KINDS[agent].preset}.yml"


def hyperparams_path(args: Args) -> Path:
    return Path(args.hyperparams) if args.hyperparams else preset_path(args.algo, args.agent)


def load_hyperparams(args: Args) -> dict[str, Any]:
    """The ``DDCTShift-v0`` section of the hyperparameter file, checked, as JSON data; a
    ``ValueError`` names the file."""
    path = hyperparams_path(args)
    doc = read_yaml(path, "hyperparameter file")
    if not isinstance(doc, dict) or not isinstance(doc.get("DDCTShift-v0"), dict):
        raise ValueError(f"{path}: needs a 'DDCTShift-v0:' mapping of hyperparameters")
    hp = dict(doc["DDCTShift-v0"])
    steps = hp.pop("n_timesteps", DEFAULT_TIMESTEPS)
    if not (isinstance(steps, (int, float)) and not isinstance(steps, bool) and math.isfinite(steps) and steps >= 1):
        raise ValueError(f"{path}: n_timesteps must be a number >= 1, got {steps!r}")
    hp["n_timesteps"] = int(steps)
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
    for section, keys in _PRESET_SECTIONS.items():
        if section in hp:
            settings = _plain(hp[section], str(path), section)
            if not isinstance(settings, dict) or set(settings) - set(keys):
                raise ValueError(f"{path}: {section} must be a mapping with keys among {', '.join(keys)}")
            hp[section] = settings
    try:
        if "correction" in hp:
            Correction(**hp["correction"])
        if "plan" in hp:  # a preset may leave the tempo range to --tempo-range: its release_max checked alone
            PlanSpace(**{"tempo_range": (1.0, 2.0), **hp["plan"]})
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: {e}") from None
    for key, value in hp.get("shaping", {}).items():
        if not (type(value) in (int, float) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{path}: shaping.{key} must be a number >= 0, got {value!r}")
    return hp


def agent_settings(args: Args, hp: dict[str, Any], source: Path) -> tuple[AgentSpec, dict[str, float]]:
    """The agent spec and the shaping weights of a run: the preset's sections (popped from ``hp``),
    overridden by the flags given; ``ValueError`` naming ``source`` for settings that make no agent."""
    kind = KINDS[args.agent]
    correction, plan, shaping = (hp.pop(section, None) for section in _PRESET_SECTIONS)
    for section, settings, wanted in (("correction", correction, kind.correction), ("plan", plan, kind.plan)):
        if settings is not None and not wanted:
            raise ValueError(f"{source}: its {section} settings do not apply to --agent {args.agent} (choose the "
                             f"kind's preset, {preset_path(args.algo, args.agent).name}, or another kind)")
    bounds = plan_space = None
    if kind.correction:
        settings = {"scale": 0.3, "throttle_share": THROTTLE_SHARE, **(correction or {})}
        if args.residual_scale is not None:
            settings["scale"] = args.residual_scale
        if args.residual_throttle_share is not None:
            settings["throttle_share"] = args.residual_throttle_share
        bounds = Correction(**settings)
    if kind.plan:
        settings = {"release_max": None, **(plan or {})}
        if args.tempo_range:
            settings["tempo_range"] = tempo_range(args.tempo_range)
        if args.release_max is not None:
            settings["release_max"] = args.release_max or None
        if "tempo_range" not in settings:
            raise ValueError(f"--agent {args.agent} needs the plan's tempo range: --tempo-range LO,HI, or "
                             f"plan.tempo_range in {source}")
        try:
            plan_space = PlanSpace(**settings)
        except ValueError as e:
            raise ValueError(f"{source}: plan: {e}") from None
    weights = {"peak_jerk_weight": 0.0, "over_jerk_weight": 0.0, **(shaping or {})}
    for name in weights:
        if getattr(args, name) is not None:
            weights[name] = getattr(args, name)
    return AgentSpec(args.agent, bounds, plan_space), {k: float(v) for k, v in weights.items()}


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


def validation_scenarios(shifts: list[str], pedal_range: tuple[float, float], wide: bool = True
                         ) -> list[dict[str, Any]]:
    """The fixed validation set of a run on ``shifts`` within ``pedal_range``, from a generator
    seed of its own and with train.py's validation seeds, so that no checkpoint is ever chosen on
    a test suite. A run on the wide cars (``wide``) validates on shifts as cars meet them
    (``ddct_gym.scenarios.REALISTIC``, narrowed to the run's shifts and pedals); a run on the
    default cars on the ``robust`` suite's distribution (``suites.ROBUST_RANDOMIZATION``, pedal
    uniform), which it trains on."""
    released = pedal_range[0] == 0.0
    if wide:
        distribution = dataclasses.replace(REALISTIC, pedal_range=pedal_range,
                                           power_off_share=REALISTIC.power_off_share if released else 0.0)
    else:
        distribution = ScenarioDistribution(pedal_range=pedal_range, randomization=suites.ROBUST_RANDOMIZATION)
    return suites.drawn(distribution, suites.VALIDATION_GENERATOR_SEED, suites.VALIDATION_PER_SHIFT,
                        VALIDATION_SEED_BASE, shifts)


# A comfortable agent: what train.py reports the first time its validation meets it.
COMFORT_FLOOR = {"success_rate": 0.99, "comfort_share": 0.95}


def meets_comfort_floor(metrics: dict[str, float]) -> bool:
    return all(metrics[k] >= v for k, v in COMFORT_FLOOR.items())


class Validation:
    """Runs the current policy on a fixed validation set (``validation_scenarios``) and logs
    evaluate.py's metrics, and ``below_front``: the share of friction work the policy saves
    against the paper controller's ``time_scale`` front on the same set, read at the policy's
    own mean peak jerk (as ``evaluate.py --front`` measures it against
    ``ddct_gym.suites.TARGET_BELOW_FRONT``). The set's scenarios are written out, car and all,
    so the env runs them without the run's randomization."""

    def __init__(self, env_kwargs: dict[str, Any], wrap: Any) -> None:
        wide = randomize_argument(env_kwargs["randomize"]) == WIDE
        self.scenarios = validation_scenarios(env_kwargs["shifts"], env_kwargs["pedal_range"], wide)
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k not in DISTRIBUTION_KEYS}
        self.wrap = wrap
        self._sweep: dict[float, Any] | None = None

    def sweep(self) -> dict[float, Any]:
        """The controller's rollouts here, by time_scale (``baselines.controller_sweep``)."""
        if self._sweep is None:
            from baselines import controller_sweep

            self._sweep = controller_sweep(self.scenarios, self.env_kwargs)
        return self._sweep

    def __call__(self, model: Any, vecnorm: Any) -> dict[str, float]:
        """The policy's metrics; ``below_front`` (against the jerk front), ``comfort_margin`` (its
        comfort share above the controller's best setting's) and ``groups_behind`` (the kinds of
        shift, by pedal band too, where the controller at time_scale 1.0 keeps more shifts within
        the comfort bound)."""
        obs_rms = vecnorm.obs_rms if vecnorm.norm_obs else None
        policy = SB3Policy(model, obs_rms, vecnorm.clip_obs, vecnorm.epsilon)
        result = rollout(policy, self.scenarios, self.env_kwargs, wrap=self.wrap)
        metrics = summarize(result)
        sweep = {x: summarize(r) for x, r in self.sweep().items()}
        at = front_work(metrics["peak_jerk_mean"], np.array([s["peak_jerk_mean"] for s in sweep.values()]),
                        np.array([s["friction_work_mean"] for s in sweep.values()]))
        controller = summarize_groups(self.sweep()[1.0])
        behind = sum(controller[g]["comfort_share"] > own["comfort_share"]
                     for g, own in summarize_groups(result).items())
        return {**metrics, "below_front": 1.0 - metrics["friction_work_mean"] / at,
                "comfort_margin": metrics["comfort_share"] - max(s["comfort_share"] for s in sweep.values()),
                "groups_behind": float(behind)}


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


def _saves(run: Path, algo: str) -> list[tuple[float, dict[str, Path]]]:
    """The run's pickle-free saves, newest first, as (steps, files). The model saved at the end
    keeps its steps in its training state; one that cannot be read counts as the newest."""
    saves: list[tuple[float, int, dict[str, Path]]] = []
    for policy in (run / "checkpoints").glob(f"{algo}_*_steps.pth"):
        match = re.fullmatch(rf"{re.escape(algo)}_(\d+)_steps", policy.stem)
        if match:
            saves.append((int(match.group(1)), 0, checkpoint_paths(run / "checkpoints", algo, int(match.group(1)))))
    final = run_paths(run)
    if final["policy"].exists() and final["state"].exists():
        state = _readable_state(final["state"])
        saves.append((math.inf if state is None else state["num_timesteps"], 1, final))
    saves = [s for s in saves if s[2]["policy"].exists() and s[2]["state"].exists()]
    return [(steps, paths) for steps, _, paths in sorted(saves, key=lambda s: s[:2], reverse=True)]


def _readable_state(path: Path) -> dict[str, Any] | None:
    try:
        return read_training_state(path)
    except AgentFormatError:
        return None


def latest_save(run: Path, algo: str) -> tuple[int, dict[str, Path], dict[str, Any]] | None:
    """(steps, files, training state) of the run's latest pickle-free save: its checkpoints and
    the model saved at its end (or interruption); None if there is none. A latest save that
    cannot be read is an ``AgentFormatError`` naming it and the newest intact save."""
    saves = _saves(run, algo)
    for position, (_, paths) in enumerate(saves):
        state = _readable_state(paths["state"])
        if state is None:
            continue
        if position == 0:
            return state["num_timesteps"], paths, state
        broken = saves[0][1]
        raise AgentFormatError(f"{broken['state']} is truncated or not a training state file; the newest intact save "
                               f"is {paths['policy'].relative_to(run)} at {state['num_timesteps']} steps: move "
                               f"{broken['state'].name} and {broken['policy'].name} out of the way to resume from it")
    if saves:
        raise AgentFormatError(f"{saves[0][1]['state']} is truncated or not a training state file, and no earlier "
                               "save of this run is intact: start the run again")
    return None


TRIMMED_PROGRESS = "progress.trimmed.csv"


def trim_progress(path: Path, steps: int) -> int:
    """Move the rows of ``progress.csv`` logged after ``steps`` env steps (a resume from an
    earlier save logs those steps again) to ``progress.trimmed.csv`` beside it; their number."""
    if not path.is_file():
        return 0
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or "time/total_timesteps" not in rows[0]:
        return 0
    column = rows[0].index("time/total_timesteps")

    def later(row: list[str]) -> bool:
        try:
            return float(row[column]) > steps
        except (IndexError, ValueError):
            return False

    kept, moved = [r for r in rows[1:] if not later(r)], [r for r in rows[1:] if later(r)]
    if moved:
        side = path.with_name(TRIMMED_PROGRESS)
        with open(side, "a", newline="") as f:
            csv.writer(f, lineterminator="\n").writerows(([] if side.stat().st_size else [rows[0]]) + moved)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            csv.writer(f, lineterminator="\n").writerows([rows[0], *kept])
        os.replace(tmp, path)
    return len(moved)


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


def init_source(folder: Path, algo: str, spec: AgentSpec, action_mode: str
                ) -> tuple[dict[str, Any], Normalization | None]:
    """(config, normalization statistics) of the agent folder ``--init-from`` names, checked
    against this run before anything is built: the same algorithm, agent kind, action mode and
    observation layout, and valid statistics. Exits with one line naming the folder."""
    from agents.loading import acting_env_kwargs, agent_spaces

    source = folder / CONFIG_FILE
    try:
        config = normalized_config(read_config(source), source)
        if config.get("algo") != algo:
            raise AgentFormatError(f"{source} holds a {config.get('algo')!r} agent, this run trains {algo}")
        mode = acting_env_kwargs(config).get("action_mode", "absolute")
        pairs = (("agent kind", config["agent"], spec.kind), ("action_mode", mode, action_mode))
        differ = [f"{what} {theirs!r} (this run: {mine!r})" for what, theirs, mine in pairs if theirs != mine]
        if not differ:
            run = {"algo": algo, **spec.to_config(), "env_kwargs": {"action_mode": action_mode}}
            theirs_space, mine_space = agent_spaces(config)[0], agent_spaces(run)[0]
            if theirs_space != mine_space:
                differ.append(f"observations {theirs_space} (this run: {mine_space})")
        if differ:
            raise AgentFormatError(f"{source} holds an agent with {', '.join(differ)}: its observations or actions "
                                   "would mean other things here; start from an agent of the same algo, --agent and "
                                   "--action-mode")
        norm_path = folder / NORMALIZATION_FILE
        return config, Normalization.read(norm_path) if norm_path.exists() else None
    except (AgentFormatError, ValueError) as e:
        _fail(f"--init-from {folder}: {e}")
    raise AssertionError("unreachable")  # _fail exits


def init_weights(model: Any, vecnorm: Any, folder: Path, config: dict[str, Any], norm: Normalization | None) -> None:
    """Start ``model`` from the policy weights and normalization statistics of the agent folder
    ``init_source`` checked; exits with one line when the weights do not fit."""
    try:
        load_weights(model.policy, folder / POLICY_FILE, config, str(folder / CONFIG_FILE))
        if norm is not None:
            norm.apply_to(vecnorm)
    except (AgentFormatError, ValueError, KeyError, RuntimeError) as e:
        _fail(f"--init-from {folder}: {e}")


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


def check_stages(schedule: Any, pedal_range: tuple[float, float]) -> None:
    """Fail unless every stage from the schedule's current one on has a pedal in ``pedal_range``."""
    from agents.curriculum import stage_pedal_range

    for stage in schedule.stages[schedule.index:]:
        try:
            stage_pedal_range(stage, pedal_range)
        except ValueError as e:
            _fail(f"--pedal-min/--pedal-max: {e}; start at a later stage (--start-stage)")


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _json_data(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def write_config(out: Path, config: dict[str, Any]) -> None:
    atomic_write_text(out / CONFIG_FILE, json.dumps(config, indent=1, default=str) + "\n")


# Keys of config.json that a resumed run must reproduce from its flags (else the files changed).
_REPRODUCED = ("algo", "agent", "correction", "plan", "env_kwargs", "hyperparams", "shaping", "curriculum",
               "comfort_reward_weights", "seed")


class EnvTimer(VecEnvWrapper):
    """Passes everything through; ``seconds`` adds up the wall-clock time spent in the wrapped
    env's ``step_wait`` (the env's share of training)."""

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        t0 = time.perf_counter()
        result = self.venv.step_wait()
        self.seconds += time.perf_counter() - t0
        return result


# ---------------------------------------------------------------------------------------------
# Training


def run_recipe(argv: list[str]) -> None:
    """``--recipe FILE --out OUT``: every stage of the recipe (``agents/recipe.py``) in order, each
    a train.py run into ``OUT/stages/<name>`` (a finished one is kept), then the agent into
    ``OUT/agent``."""
    import shutil

    from agents import recipe
    from agents.gated import write_gated
    from agents.loading import export_checkpoint

    parser = _Parser(prog="train.py", description=recipe.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recipe", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    ns = parser.parse_args(argv)
    try:
        plan = recipe.load(ns.recipe, tuple(f.name for f in dataclasses.fields(Args)))
    except ValueError as e:
        _fail(str(e))
    agent = ns.out / "agent"
    if agent.exists():
        _fail(f"--out {ns.out}: its agent folder {agent} exists already; choose another --out")
    agents: dict[str, Path] = {}
    for stage in plan.stages:
        run = ns.out / "stages" / stage.name
        if not _finished(run):
            main(recipe.stage_argv(stage, agents, run) + (["--overwrite"] if run.exists() else []))
        agents[stage.name] = run
        if stage.checkpoint is not None:
            chosen = run.with_name(f"{stage.name}_at_{stage.checkpoint}")
            if not (chosen / CONFIG_FILE).is_file():
                try:
                    export_checkpoint(run, stage.checkpoint, chosen)
                except ValueError as e:
                    _fail(f"{ns.recipe}: stage {stage.name!r}: {e}")
            agents[stage.name] = chosen
    if plan.gate:
        experts = {role: recipe.expert(value, agents) for role, value in plan.gate.items()}
        try:
            write_gated(agent, **experts, **plan.gate_settings)
        except ValueError as e:
            _fail(f"{ns.recipe}: gated: {e}")
    else:
        agent.mkdir(parents=True)
        for name in (CONFIG_FILE, POLICY_FILE, NORMALIZATION_FILE):
            shutil.copyfile(agents[plan.stages[-1].name] / name, agent / name)
    print(f"train.py: the recipe {ns.recipe} wrote the agent {agent}")


def _finished(run: Path) -> bool:
    """Whether ``run`` holds a train.py run that finished."""
    try:
        return bool(read_config(run / CONFIG_FILE).get("finished"))
    except (OSError, ValueError):
        return False


def main(argv: list[str] | None = None) -> None:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    argv = sys.argv[1:] if argv is None else argv
    if any(a == "--recipe" or a.startswith("--recipe=") for a in argv):
        run_recipe(argv)
        return
    args = parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    command = " ".join(["python", "train.py", *(argv if argv is not None else sys.argv[1:])])
    try:
        hp = load_hyperparams(args)
    except ValueError as e:
        _fail(str(e))
    preset_steps = hp.pop("n_timesteps")
    if not args.total_timesteps:  # rl-zoo3's rule: the file's budget unless the flag gives one
        args = dataclasses.replace(args, total_timesteps=preset_steps)
    hp_path = hyperparams_path(args)
    try:
        spec, shaping = agent_settings(args, hp, hp_path)
    except ValueError as e:
        _fail(str(e))
    n_envs = args.n_envs or int(hp.pop("n_envs", 16))
    hp.pop("n_envs", None)
    normalize = hp.pop("normalize")
    policy_name = hp.pop("policy", "MlpPolicy")
    if args.algo == "ppo" and "n_steps" in hp:  # a minibatch no larger than one rollout
        hp["batch_size"] = min(int(hp.get("batch_size", 64)), int(hp["n_steps"]) * n_envs)
    preset = dict(hp.pop("env_kwargs"))
    comfort_weights = hp.pop("comfort_reward_weights", None)
    curriculum_name = hp.pop("curriculum", None)
    # What a preset leaves out is the registered task's (TASK_KWARGS), as for gym.make_vec.
    randomize = {"default": True, "wide": "wide"}.get(
        args.randomization, args.randomize or preset.get("randomize", TASK_KWARGS["randomize"]))
    env_kwargs = {"shifts": shift_list(args.shifts), "pedal_range": (args.pedal_min, args.pedal_max),
                  "power_off_share": args.power_off_share, "speed_spread": args.speed_spread,
                  "replay_hard": args.replay_hard, "randomize": randomize,
                  "action_mode": args.action_mode or preset.get("action_mode", TASK_KWARGS["action_mode"])}
    try:
        env_kwargs["reward_weights"] = reward_weights(args.reward, preset.get("reward_weights",
                                                                              TASK_KWARGS["reward_weights"]))
    except ValueError as e:
        _fail(str(e))
    init = init_source(Path(args.init_from), args.algo, spec, env_kwargs["action_mode"]) if args.init_from else None

    # Environment: native vector env -> the kind's wrapper and the shaping (for the plan kind: the
    # shaping, then the bandit) -> SB3 adapter -> timer -> monitor -> normalization.
    venv = gym.make_vec("DDCTShift-v0", num_envs=n_envs, **env_kwargs)
    curriculum = None
    if curriculum_name:
        from agents.curriculum import CURRICULA, make_callback

        comfort = dataclasses.replace(env_kwargs["reward_weights"], **(comfort_weights or {}))
        curriculum = make_callback(CURRICULA[curriculum_name], env_kwargs["reward_weights"], comfort,
                                   randomization=env_kwargs["randomize"] or True, pedal_range=env_kwargs["pedal_range"])
        names = [stage.name for stage in CURRICULA[curriculum_name]]
        if args.start_stage:
            if args.start_stage not in names:
                _fail(f"--start-stage {args.start_stage!r} is not a stage of the curriculum {curriculum_name} "
                      f"({', '.join(names)})")
            curriculum.schedule.index = names.index(args.start_stage)
        if not args.resume:
            check_stages(curriculum.schedule, env_kwargs["pedal_range"])
    elif args.start_stage:
        _fail(f"--start-stage: {hp_path} has no curriculum")
    config = {"algo": args.algo, **spec.to_config(),
              "env_kwargs": {**env_kwargs, "shifts": list(env_kwargs["shifts"]),
                             "pedal_range": list(env_kwargs["pedal_range"]),
                             "reward_weights": dataclasses.asdict(env_kwargs.get("reward_weights", RewardWeights()))},
              "hyperparams": {**hp, "policy": policy_name, "normalize": normalize, "n_envs": n_envs},
              "hyperparams_file": str(hp_path), "shaping": shaping, "curriculum": curriculum_name,
              "comfort_reward_weights": comfort_weights, "seed": args.seed, "args": dataclasses.asdict(args),
              "command": command}
    shaped = None
    if shaping["peak_jerk_weight"] or shaping["over_jerk_weight"]:
        shaped = functools.partial(PeakJerkShaping, peak_weight=shaping["peak_jerk_weight"],
                                   over_weight=shaping["over_jerk_weight"])
    adapter = SB3VecEnv(spec.training_env(venv, shaped), final_info_keys=(*EPISODE_KEYS, "shift_duration"))
    adapter.seed(args.seed)
    timer = EnvTimer(adapter)
    monitored = VecMonitor(timer, info_keywords=EPISODE_KEYS)
    vecnorm = VecNormalize(monitored, gamma=hp.get("gamma", 0.99), **normalize)
    sb3_hp = {**hp, **({"policy_kwargs": policy_kwargs_for_sb3(hp["policy_kwargs"])} if "policy_kwargs" in hp else {})}
    try:
        model = algo_class(args.algo)(policy_name, vecnorm, seed=args.seed, device="cpu", verbose=0, **sb3_hp)
    except (TypeError, ValueError) as e:
        _fail(f"{hp_path}: {args.algo.upper()} does not take these hyperparameters ({e})")

    if args.resume:
        try:
            stored = normalized_config(read_config(out / CONFIG_FILE), out / CONFIG_FILE)
        except AgentFormatError as e:
            _fail(f"--resume {out}: {e}")
        missing = [k for k in _REPRODUCED if k not in stored]
        if missing:
            _fail(f"--resume {out}: {out / CONFIG_FILE} lacks {', '.join(missing)}, which train.py writes: the run's "
                  "settings cannot be checked; restore the keys, or start a new run with --init-from")
        differ = [k for k in _REPRODUCED if _json_data(stored[k]) != _json_data(config[k])]
        if differ:
            _fail(f"--resume {out}: the run's settings do not follow from its flags ({', '.join(differ)} differ "
                  f"from {out / CONFIG_FILE}; did {stored.get('hyperparams_file', 'its hyperparameter file')} change?)")
        try:
            save = latest_save(out, args.algo)
        except AgentFormatError as e:
            _fail(f"--resume {out}: {e}")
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
            started = state.get("extra", {}).get("curriculum_stage_start")
            curriculum.stage_started_at = None if started is None else int(started)
            check_stages(curriculum.schedule, env_kwargs["pedal_range"])
        config = {**stored, "args": {**stored.get("args", {}), **{k: getattr(args, k) for k in RUNTIME_FLAGS}}}
        trimmed = trim_progress(out / "progress.csv", start_steps)
        print(f"resumed {out} from {paths['policy'].relative_to(out)} at {start_steps} steps"
              + (f" ({trimmed} later rows of progress.csv moved to {TRIMMED_PROGRESS})" if trimmed else ""))
    else:
        if init is not None:
            init_weights(model, vecnorm, Path(args.init_from), *init)
            if args.init_log_std is not None:
                with torch.no_grad():
                    model.policy.log_std.fill_(args.init_log_std)
        if args.overwrite and out.is_dir() and any(out.iterdir()):
            try:
                clear_folder(out, "--out", keep=inputs_of(args))
            except ValueError as e:
                _fail(str(e))
        out.mkdir(parents=True, exist_ok=True)
        start_steps = 0
    session = {"command": command, "started": _now(), "start_steps": start_steps, "status": "running"}
    config.update(finished=False, status="running", sessions=[*config.get("sessions", []), session])
    write_config(out, config)
    model.set_logger(make_logger(out))

    validation = Validation(env_kwargs, spec.wrapper())

    class ValidationCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = model.num_timesteps + args.eval_freq if args.eval_freq else None

        def _on_step(self) -> bool:
            if self.next_at is not None and self.num_timesteps >= self.next_at:
                self.next_at += args.eval_freq
                metrics = validation(self.model, vecnorm)
                for k, v in metrics.items():
                    self.logger.record(f"validation/{k}", v)
                if "comfortable_at" not in config and meets_comfort_floor(metrics):
                    config["comfortable_at"] = {"steps": int(self.num_timesteps),
                                                "wall_s": time.perf_counter() - t0}
                    print(f"validation: {100 * metrics['success_rate']:.1f} % success, "
                          f"{100 * metrics['comfort_share']:.1f} % within {COMFORT_JERK:g} m/s^3 at "
                          f"{self.num_timesteps} steps, {config['comfortable_at']['wall_s'] / 60:.1f} min of training",
                          flush=True)
            return True

    def extra() -> dict[str, int]:
        if curriculum is None:
            return {}
        started = curriculum.stage_started_at
        return {"curriculum_stage": curriculum.schedule.index, **({} if started is None else
                                                                  {"curriculum_stage_start": int(started)})}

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
                            "env_s": timer.seconds, "env_share": timer.seconds / max(wall, 1e-9),
                            "total_timesteps": int(model.num_timesteps)}
        if spec.shift_steps:  # one step is one whole shift: its rate is the shifts' rate
            config["timing"]["shifts_per_s"] = config["timing"]["steps_per_s"]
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
    unit = "shifts" if spec.shift_steps else "steps"
    print(f"trained {steps} {unit} in {wall:.0f} s ({steps / max(wall, 1e-9):.0f} {unit}/s, "
          f"env {100 * timer.seconds / max(wall, 1e-9):.0f} % of the time); wrote {out}")
    if final:
        print("validation:", json.dumps({k: round(v, 3) for k, v in final.items()}))
    if args.eval_freq:
        met = config.get("comfortable_at")
        print(f"comfortable ({COMFORT_FLOOR['success_rate']:.0%} success, {COMFORT_FLOOR['comfort_share']:.0%} within "
              f"{COMFORT_JERK:g} m/s^3 on the validation): "
              + (f"first at {met['steps']} steps, {met['wall_s'] / 60:.1f} min" if met else "not reached"))


def plot_learning_curve(out: Path) -> None:
    from agents.curves import plot

    plot([out], out / "learning_curve.png")


if __name__ == "__main__":
    main()
