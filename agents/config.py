"""One typed run configuration: the flags and the preset of a training run, parsed and checked once.

``parse_args`` reads train.py's flags into ``Args`` (with ``--resume``: the run's own flags from
its ``config.json``, which given flags must agree with). ``RunConfig.build`` then reads the
preset (an rl-zoo3-style YAML file, ``agents/hyperparams/<algo><kind's preset>.yml`` unless
``--hyperparams`` names another) and applies the flags over it: the algorithm, the agent kind and
its settings, the env arguments with their ``RewardWeights``, the curriculum, SB3's
hyperparameters and the seed. Errors name the flag or the file and key.

A ``RunConfig`` is saved with its run (``to_json``, the run's ``config.json``) and read back with
``from_json``; ``--resume`` continues a run only when the requested configuration equals the
saved one (``reproduces``).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents import folder as run_folder
from agents.flags import flag, parse, parser_of, to_argv
from agents.folder import CONFIG_FILE, AgentFormatError, check_clearable, check_out_folder, read_config, read_yaml
from agents.frame_stack import FRAME_STACK_KEY, frame_stack_of
from agents.kinds import KINDS, AgentSpec
from agents.plan_residual import PlanSpace
from agents.residual import THROTTLE_SHARE, Correction
from agents.sb3_loading import ACTIVATIONS, ALGOS, agent_spec, outside, policy_kwargs_for_sb3
from agents.validation import VALIDATION_SEED_BASE
from ddct_gym.env import ACTION_MODES, TASK_KWARGS, RewardWeights
from ddct_gym.launch import LAUNCH_REWARD
from ddct_gym.scenarios import MAX_SPEED_SPREAD, SHIFTS, parse_shift, temperature_range

DEFAULT_TIMESTEPS = 200_000  # a run's steps when neither the flag nor the hyperparameter file gives them
SHIFT_ENV, LAUNCH_ENV = "DDCTShift-v0", "DDCTLaunch-v0"
ENV_IDS = (SHIFT_ENV, LAUNCH_ENV)  # the envs a run trains on: its preset's section is named by one
# DDCTLaunch-v0 as registered (its classes' defaults, the thermal network on)
LAUNCH_TASK_KWARGS: dict[str, Any] = {"action_mode": "absolute", "randomize": False,
                                      "reward_weights": dataclasses.asdict(LAUNCH_REWARD)}
# train.py's flags that shape DDCTShift-v0's shifts: a launch run leaves them at their defaults
_SHIFT_ONLY_FLAGS = {"shifts": "all", "power_off_share": 0.0, "speed_spread": 0.0}


@dataclass(frozen=True)
class Args:
    """The flags of train.py, with their defaults (``python train.py --help``)."""

    algo: str = "ppo"
    """ppo, sac or tqc (sb3-contrib's truncated quantile critics)"""
    agent: str = "direct"
    """the agent kind, what the policy acts through (agents/kinds.py): direct (the env's own actions),
    residual (a correction of the paper controller's action), plan (the controller's plan per shift,
    one step per shift), plan+residual (the plan and a correction, 10 ms steps)"""
    preset: str = ""
    """the training recipe: agents/hyperparams/<algo>_<preset>.yml (plain: <algo>.yml); default: the
    kind's (direct: scratch, the registered task then comfort; the others: the kind's name)"""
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
    shield: bool = False
    """train and validate with the safety shield on (ddct_gym.shield: every action projected onto the
    transmission's safety invariants); the agent then acts through it wherever it is evaluated"""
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
    workers: int = 1
    """worker processes that step the training env's sub-envs in shards (1: one process); the
    results are the same to the bit for any count, so a resumed run may change it"""


# Flags of one invocation, never restored by --resume; and the ones a resumed run may change.
PER_INVOCATION = ("resume", "out", "overwrite", "init_from", "start_stage")
RUNTIME_FLAGS = ("total_timesteps", "progress_bar", "torch_threads", "workers")


def parse_args(argv: list[str] | None = None, description: str | None = None) -> Args:
    """train.py's flags, checked (``description``: its ``--help`` text); exits with one line naming the flag."""
    args, parser = parse(Args, argv, "train.py", description)
    if args.resume and (args.init_from or args.start_stage):
        parser.error("--resume continues a run where it stopped: --init-from and --start-stage start new runs only")
    if args.resume:  # the flags given, told from defaults
        args = _restored(parser, args, vars(parser_of(Args, "train.py", suppress=True).parse_args(argv)))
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
        spec = agent_spec(config, run / CONFIG_FILE)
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
    restored["agent"] = spec.kind
    for name, value in given.items():
        if name in PER_INVOCATION:
            continue
        if name in RUNTIME_FLAGS:
            restored[name] = value
        elif value != restored[name]:
            parser.error(f"{flag(name)} {value!r} contradicts {run / CONFIG_FILE}, where the run has "
                         f"{restored[name]!r}: --resume continues a run with its own flags (only --total-timesteps, "
                         "--torch-threads, --workers and --[no-]progress-bar may change)")
    if "out" in given and Path(given["out"]).resolve() != run.resolve():
        parser.error(f"--out {given['out']} is not the run folder {run}: a resumed run stays in its folder")
    restored.update(resume=str(run), out=str(run), overwrite=False)
    return Args(**restored)


def _of_flag_type(value: Any, kind: str) -> bool:
    """Whether a value from config.json's args is of its flag's type (``Args``' annotation)."""
    number = type(value) in (int, float) and math.isfinite(value)
    return {"bool": type(value) is bool, "int": type(value) is int, "str": type(value) is str,
            "float": number, "float | None": value is None or number}[kind]


def tempo_range(spec: str) -> tuple[float, float]:
    """'lo,hi' as (lo, hi) with 0 < lo < hi; ``ValueError`` otherwise."""
    try:
        lo, hi = (float(x) for x in spec.split(","))
    except ValueError:
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"--tempo-range takes 'lo,hi' with 0 < lo < hi, got {spec!r}")
    return lo, hi


# The numeric flags' ranges: name -> (lowest, highest, whether the lowest is allowed).
_INTERVALS = {"n_envs": (0, math.inf, True), "eval_freq": (0, math.inf, True), "checkpoint_freq": (0, math.inf, True),
              "torch_threads": (1, math.inf, True), "workers": (1, math.inf, True), "residual_scale": (0, 2, False),
              "residual_throttle_share": (0, math.inf, False), "release_max": (0, math.inf, True),
              "power_off_share": (0, 1, True), "replay_hard": (0, 1, True), "speed_spread": (0, MAX_SPEED_SPREAD, True)}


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
    with_correction = ", ".join(k for k, v in KINDS.items() if v.correction)
    with_plan = ", ".join(k for k, v in KINDS.items() if v.plan)
    for name, needs, kinds in (("residual_scale", kind.correction, with_correction),
                               ("residual_throttle_share", kind.correction, with_correction),
                               ("tempo_range", kind.plan, with_plan), ("release_max", kind.plan, with_plan)):
        if getattr(args, name) not in (None, "") and not needs:
            parser.error(f"{flag(name)} applies to the agent kinds {kinds}, not to --agent {args.agent}")
    for name, interval in _INTERVALS.items():
        bounds = None if getattr(args, name) is None else outside(getattr(args, name), *interval)
        if bounds:
            parser.error(f"{flag(name)} must be a finite number {bounds}, got {getattr(args, name)}")
    if args.tempo_range:
        try:
            tempo_range(args.tempo_range)
        except ValueError as e:
            parser.error(str(e))
    if not 0 <= args.seed < VALIDATION_SEED_BASE:
        parser.error(f"--seed must be in [0, {VALIDATION_SEED_BASE}) so that training never sees evaluation seeds")
    try:
        shift_list(args.shifts)
    except ValueError as e:
        parser.error(f"--shifts: {e}")
    if not 0.0 <= args.pedal_min <= args.pedal_max <= 1.0:
        parser.error(f"--pedal-min and --pedal-max must satisfy 0 <= min <= max <= 1, got {args.pedal_min}, "
                     f"{args.pedal_max}")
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
    if args.hyperparams and args.preset:
        parser.error("--preset and --hyperparams exclude each other: --hyperparams names the preset file itself")
    if args.preset and not preset_path(args.algo, args.preset).is_file():
        parser.error(f"--preset {args.preset}: no preset {preset_path(args.algo, args.preset).name} for "
                     f"--algo {args.algo}; the presets: {', '.join(presets(args.algo))}")
    kind_preset = preset_path(args.algo, KINDS[args.agent].preset)
    if not (args.hyperparams or args.preset or args.resume or kind_preset.is_file()):
        parser.error(f"--agent {args.agent} trains from its preset {kind_preset.name}, which --algo {args.algo} does "
                     f"not have; name one with --preset ({', '.join(presets(args.algo))}) or --hyperparams")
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
_PRESET_ENV_KEYS = ("action_mode", "randomize", "reward_weights", "clutch_temperature_range")
# The kind's settings a preset may hold, beside SB3's hyperparameters: section -> its keys.
_PRESET_SECTIONS = {"correction": ("scale", "throttle_share"), "plan": ("tempo_range", "release_max")}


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
                return last
            raise refuse(node, "unknown name")
        raise refuse(node, "not allowed")

    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as e:
        raise ValueError(f"{source}: policy_kwargs {text!r} is not an expression ({e.msg})") from None
    kwargs = value(tree.body, None)
    if not isinstance(kwargs, dict):
        raise ValueError(f"{source}: policy_kwargs {text!r} must be a dict(...)")
    return kwargs


HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"


def preset_path(algo: str, preset: str) -> Path:
    """A preset's file: agents/hyperparams/<algo>_<preset>.yml (``plain``: <algo>.yml, rl-zoo3's name)."""
    return HYPERPARAMS_DIR / (f"{algo}.yml" if preset == "plain" else f"{algo}_{preset}.yml")


def presets(algo: str) -> list[str]:
    """The shipped presets of an algorithm, by name."""
    return sorted("plain" if p.stem == algo else p.stem.removeprefix(f"{algo}_")
                  for p in HYPERPARAMS_DIR.glob(f"{algo}*.yml") if p.stem == algo or p.stem.startswith(f"{algo}_"))


def hyperparams_path(args: Args) -> Path:
    if args.hyperparams:
        return Path(args.hyperparams)
    return preset_path(args.algo, args.preset or KINDS[args.agent].preset)


def load_hyperparams(args: Args) -> dict[str, Any]:
    """The hyperparameter file's one section, named by the env id it trains on (``ENV_IDS``, as
    rl-zoo3 names it), checked, as JSON data with that id as ``env_id``; a ``ValueError`` names the file."""
    path = hyperparams_path(args)
    doc = read_yaml(path, "hyperparameter file")
    sections = [k for k in ENV_IDS if isinstance(doc, dict) and isinstance(doc.get(k), dict)]
    if len(sections) != 1:
        raise ValueError(f"{path}: needs one mapping of hyperparameters named by its env, "
                         f"{' or '.join(repr(k + ':') for k in ENV_IDS)}")
    hp = dict(doc[sections[0]])
    hp["env_id"] = sections[0]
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
    hp["normalize"] = run_folder.plain_data(normalize, f"{path}: normalize")
    if FRAME_STACK_KEY in hp:
        frame_stack_of(hp, str(path))
    if isinstance(hp.get("policy_kwargs"), str):  # rl-zoo3 writes them as Python expressions
        hp["policy_kwargs"] = parse_policy_kwargs(hp["policy_kwargs"], str(path))
    elif "policy_kwargs" in hp:
        hp["policy_kwargs"] = run_folder.plain_data(hp["policy_kwargs"], f"{path}: policy_kwargs")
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
    if "reward_weights" in env:
        env["reward_weights"] = _checked_weights(env["reward_weights"], path, "env_kwargs.reward_weights")
    if env.get("clutch_temperature_range") is not None:
        try:
            env["clutch_temperature_range"] = list(temperature_range(env["clutch_temperature_range"]))
        except ValueError as e:
            raise ValueError(f"{path}: env_kwargs.{e}") from None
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
            settings = run_folder.plain_data(hp[section], f"{path}: {section}")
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
    return hp


def agent_settings(args: Args, hp: dict[str, Any], source: Path) -> AgentSpec:
    """The agent spec of a run: the preset's sections (popped from ``hp``), overridden by the
    flags given; ``ValueError`` naming ``source`` for settings that make no agent."""
    kind = KINDS[args.agent]
    correction, plan = (hp.pop(section, None) for section in _PRESET_SECTIONS)
    for section, settings, wanted in (("correction", correction, kind.correction), ("plan", plan, kind.plan)):
        if settings is not None and not wanted:
            raise ValueError(f"{source}: its {section} settings do not apply to --agent {args.agent} (choose the "
                             f"kind's preset, {preset_path(args.algo, KINDS[args.agent].preset).name}, or another "
                             "kind)")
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
    return AgentSpec(args.agent, bounds, plan_space)


def _launch_env_kwargs(args: Args, env_kwargs: dict[str, Any], curriculum: str | None, spec: AgentSpec,
                       source: Path) -> dict[str, Any]:
    """DDCTLaunch-v0's arguments of a run: the pedal range, randomization, action mode, reward
    weights, and the shield and the hard-launch replay where on; ``ValueError`` for what shapes
    shifts only (the shift flags, a curriculum, a kind other than direct)."""
    for name, default in _SHIFT_ONLY_FLAGS.items():
        if getattr(args, name) != default:
            raise ValueError(f"{flag(name)} shapes DDCTShift-v0's shifts; {source} trains on {LAUNCH_ENV}")
    if curriculum or spec.kind != "direct":
        raise ValueError(f"{source}: a {LAUNCH_ENV} run takes --agent direct and no curriculum")
    keys = ("pedal_range", "randomize", "clutch_temperature_range", "action_mode", "reward_weights", "shield")
    # the hard-launch replay only where on: a run without it keeps the config.json it had
    return {**{k: env_kwargs[k] for k in keys if k in env_kwargs},
            **({"replay_hard": env_kwargs["replay_hard"]} if env_kwargs.get("replay_hard") else {})}


def _checked_weights(weights: Any, path: Path, what: str) -> dict[str, float]:
    if not isinstance(weights, dict):
        raise ValueError(f"{path}: {what} must be a mapping of RewardWeights fields")
    try:
        RewardWeights(**weights)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: {what}: {e}") from None
    return run_folder.plain_data(weights, f"{path}: {what}")


def _check_workers(args: Args, env_id: str, n_envs: int) -> None:
    """``ValueError`` naming ``--workers`` where the sharded training env cannot run the run."""
    if env_id != SHIFT_ENV:
        raise ValueError(f"--workers {args.workers}: the sharded vector env runs {SHIFT_ENV} only, not {env_id}")
    if args.replay_hard:
        raise ValueError(f"--workers {args.workers}: --replay-hard draws from the whole batch's pool of hard shifts; "
                         "use --workers 1")
    if args.workers > n_envs:
        raise ValueError(f"--workers {args.workers} must be at most the run's sub-envs (n_envs {n_envs})")


# ---------------------------------------------------------------------------------------------
# The run configuration


# Keys of config.json that make the run what it is: a resumed run must reproduce them from its flags.
REPRODUCED = ("algo", "agent", "correction", "plan", "env_kwargs", "hyperparams", "curriculum",
              "comfort_reward_weights", "seed")


def _json_data(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


@dataclass(frozen=True)
class RunConfig:
    """Everything a training run is, built once from its flags and preset (``build``).

    ``env_kwargs`` are the arguments of ``gym.make_vec("DDCTShift-v0", ...)`` (the registered
    task's where the preset and flags leave them out); ``hyperparams`` are SB3's, plus ``policy``,
    ``normalize`` (VecNormalize's arguments) and ``n_envs``; ``comfort_reward_weights`` override
    the env's weights in the curriculum's comfort stages."""

    algo: str
    spec: AgentSpec
    env_kwargs: dict[str, Any]
    hyperparams: dict[str, Any]
    hyperparams_file: str
    curriculum: str | None
    comfort_reward_weights: dict[str, float] | None
    seed: int
    args: Args
    command: str = ""
    env_id: str = SHIFT_ENV

    @property
    def n_envs(self) -> int:
        return int(self.hyperparams["n_envs"])

    @property
    def reward_weights(self) -> RewardWeights:
        return self.env_kwargs["reward_weights"]

    def sb3_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of SB3's algorithm class (beside the policy name and the env)."""
        hp = {k: v for k, v in self.hyperparams.items() if k not in ("policy", "normalize", "n_envs", FRAME_STACK_KEY)}
        if "policy_kwargs" in hp:
            hp["policy_kwargs"] = policy_kwargs_for_sb3(hp["policy_kwargs"])
        return hp

    @classmethod
    def build(cls, args: Args, command: str = "") -> RunConfig:
        """The run of ``args`` (checked by ``parse_args``): its preset read and the flags applied
        over it; ``ValueError`` naming the file or flag for settings that make no run."""
        hp = load_hyperparams(args)
        env_id = hp.pop("env_id")
        preset_steps = hp.pop("n_timesteps")
        if not args.total_timesteps:  # rl-zoo3's rule: the file's budget unless the flag gives one
            args = dataclasses.replace(args, total_timesteps=preset_steps)
        spec = agent_settings(args, hp, hyperparams_path(args))
        n_envs = args.n_envs or int(hp.pop("n_envs", 16))
        hp.pop("n_envs", None)
        normalize = hp.pop("normalize")
        policy_name = hp.pop("policy", "MlpPolicy")
        if args.algo == "ppo" and "n_steps" in hp:  # a minibatch no larger than one rollout
            hp["batch_size"] = min(int(hp.get("batch_size", 64)), int(hp["n_steps"]) * n_envs)
        preset = dict(hp.pop("env_kwargs"))
        comfort_weights = hp.pop("comfort_reward_weights", None)
        curriculum = hp.pop("curriculum", None)
        # What a preset leaves out is the registered task's (TASK_KWARGS), as for gym.make_vec.
        task = TASK_KWARGS if env_id == SHIFT_ENV else LAUNCH_TASK_KWARGS
        randomize = {"default": True, "wide": "wide"}.get(
            args.randomization, args.randomize or preset.get("randomize", task["randomize"]))
        env_kwargs = {"shifts": shift_list(args.shifts), "pedal_range": (args.pedal_min, args.pedal_max),
                      "power_off_share": args.power_off_share, "speed_spread": args.speed_spread,
                      "replay_hard": args.replay_hard, "randomize": randomize,
                      "action_mode": args.action_mode or preset.get("action_mode", task["action_mode"]),
                      "reward_weights": reward_weights(args.reward, preset.get("reward_weights",
                                                                               task["reward_weights"]))}
        if args.shield:  # only where on: an unshielded run's config.json stays as it was
            env_kwargs["shield"] = True
        if preset.get("clutch_temperature_range") is not None:  # likewise: only where a preset draws them
            env_kwargs["clutch_temperature_range"] = preset["clutch_temperature_range"]
        if args.workers > 1:
            _check_workers(args, env_id, n_envs)
        if args.start_stage and not curriculum:
            raise ValueError(f"--start-stage: {hyperparams_path(args)} has no curriculum")
        if env_id == LAUNCH_ENV:
            env_kwargs = _launch_env_kwargs(args, env_kwargs, curriculum, spec, hyperparams_path(args))
        return cls(algo=args.algo, spec=spec, env_kwargs=env_kwargs,
                   hyperparams={**hp, "policy": policy_name, "normalize": normalize, "n_envs": n_envs},
                   hyperparams_file=str(hyperparams_path(args)), curriculum=curriculum,
                   comfort_reward_weights=comfort_weights, seed=args.seed, args=args, command=command,
                   env_id=env_id)

    @classmethod
    def from_preset(cls, path: str | Path, overrides: dict[str, Any] | None = None) -> RunConfig:
        """The run of a preset file with ``overrides`` of train.py's flags (by field name, e.g.
        ``{"seed": 2, "total_timesteps": 10_000}``), checked as the command line is."""
        argv = ["--hyperparams", str(path), *to_argv(overrides or {})]
        return cls.build(parse_args(argv))

    def to_json(self) -> dict[str, Any]:
        """The run's ``config.json`` data (JSON types only); ``env_id`` where it is not DDCTShift-v0."""
        env = self.env_kwargs
        return {"algo": self.algo, **self.spec.to_config(), **({} if self.env_id == SHIFT_ENV else
                                                                {"env_id": self.env_id}),
                "env_kwargs": {**env, **({"shifts": list(env["shifts"])} if "shifts" in env else {}),
                               "pedal_range": list(env["pedal_range"]),
                               "reward_weights": dataclasses.asdict(env["reward_weights"])},
                "hyperparams": _json_data(self.hyperparams), "hyperparams_file": self.hyperparams_file,
                "curriculum": self.curriculum,
                "comfort_reward_weights": self.comfort_reward_weights, "seed": self.seed,
                "args": dataclasses.asdict(self.args), "command": self.command}

    @classmethod
    def from_json(cls, config: dict[str, Any], source: str | Path = CONFIG_FILE) -> RunConfig:
        """A saved run's configuration (``to_json``'s data); ``AgentFormatError`` naming
        ``source`` for a file train.py did not write."""
        missing = [k for k in (*REPRODUCED, "args") if k not in config]
        if missing:
            raise AgentFormatError(f"{source} lacks {', '.join(missing)}, which train.py writes")
        names = {f.name for f in dataclasses.fields(Args)}
        try:
            args = Args(**{k: v for k, v in config["args"].items() if k in names})
            env_id = config.get("env_id", SHIFT_ENV)
            if env_id not in ENV_IDS:
                raise ValueError(f"env_id {env_id!r} is not one of {', '.join(ENV_IDS)}")
            env = dict(config["env_kwargs"])
            env.update(pedal_range=tuple(env["pedal_range"]), reward_weights=RewardWeights(**env["reward_weights"]),
                       **({"shifts": tuple(env["shifts"])} if env_id == SHIFT_ENV else {}))
            return cls(algo=config["algo"], spec=agent_spec(config, source), env_kwargs=env,
                       hyperparams=dict(config["hyperparams"]), hyperparams_file=config.get("hyperparams_file", ""),
                       curriculum=config["curriculum"],
                       comfort_reward_weights=config["comfort_reward_weights"], seed=int(config["seed"]), args=args,
                       command=config.get("command", ""), env_id=env_id)
        except (TypeError, ValueError, KeyError) as e:
            raise AgentFormatError(f"{source}: not a run configuration train.py wrote ({type(e).__name__}: {e})") \
                from None

    def differences(self, other: RunConfig) -> list[str]:
        """The ``REPRODUCED`` keys in which two runs differ (none: ``other`` continues this run)."""
        mine, theirs = self.to_json(), other.to_json()
        return [k for k in REPRODUCED if _json_data(mine[k]) != _json_data(theirs[k])]
