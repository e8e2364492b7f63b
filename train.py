"""Train a PPO or SAC shift policy on DDCTShift-v0 (native vector env, no subprocesses).

    python train.py --algo ppo --total-timesteps 2000000 --randomize --out runs/ppo
    python train.py --algo sac --residual --out runs/sac_residual
    python train.py --resume runs/ppo/checkpoints/ppo_400000_steps.zip --out runs/ppo

Writes into ``--out``: ``model.zip``, ``vecnormalize.pkl``, ``config.json`` (algorithm,
residual, env kwargs, hyperparameters, seed, timing), ``progress.csv`` and TensorBoard logs,
``checkpoints/``, and ``learning_curve.png`` (validation metrics over training). The folder is
an agent that ``evaluate.py --policy FOLDER`` evaluates.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.loading import ALGOS, _algo_class, agent_policy, residual_wrapper
from agents.plan_bandit import PlanBanditVectorEnv
from agents.shaping import PeakJerkShaping
from ddct_gym.env import RewardWeights
from ddct_gym.metrics import front_work
from ddct_gym.rollout import rollout, summarize
from ddct_gym.sb3 import SB3VecEnv
from ddct_gym.scenarios import SHIFTS, scenario_dicts

EPISODE_KEYS = ("friction_work", "peak_jerk", "success")
VALIDATION_SEED_BASE = 500_000_000  # disjoint from training seeds (< 5e8) and evaluation seeds (>= 1e9)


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
    the correction on top; the plan ranges come from its config"""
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
    eval_freq: int = 50_000
    """environment steps between validation runs (0: never)"""
    checkpoint_freq: int = 100_000
    """environment steps between checkpoints (0: never)"""
    resume: str = ""
    """a checkpoint zip to continue from (its vecnormalize pkl is found beside it)"""
    progress_bar: bool = True
    torch_threads: int = 2


def parse_args(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default)
        else:
            kind = {"int": int, "float": float, "str": str}[f.type if isinstance(f.type, str) else f.type.__name__]
            parser.add_argument(flag, type=kind, default=f.default)
    args = Args(**vars(parser.parse_args(argv)))
    if args.algo not in ALGOS:
        parser.error(f"--algo must be one of {ALGOS}")
    if args.agent not in AGENTS:
        parser.error(f"--agent must be one of {AGENTS}")
    if args.residual:
        args.agent = "plain"  # the residual and plan kinds have presets of their own
    if args.residual_tempo and (not args.residual or len(args.residual_tempo.split(",")) != 2):
        parser.error("--residual-tempo takes 'lo,hi' and needs --residual")
    if args.residual_release and not args.residual_tempo:
        parser.error("--residual-release needs --residual-tempo")
    if args.residual_planner and (not args.residual or args.residual_tempo or args.plan_only or args.plan_mask):
        parser.error("--residual-planner needs --residual and takes the plan ranges from the planner's config "
                     "(no --residual-tempo, --plan-only or --plan-mask)")
    if args.plan_only and (not args.residual_tempo or args.plan_mask):
        parser.error("--plan-only needs --residual-tempo, and excludes --plan-mask")
    if args.plan_mask and (args.algo != "ppo" or not args.residual_tempo):
        parser.error("--plan-mask needs --algo ppo and --residual-tempo")
    if not 0 <= args.seed < VALIDATION_SEED_BASE:
        parser.error(f"--seed must be in [0, {VALIDATION_SEED_BASE}) so that training never sees evaluation seeds")
    return args


def shift_list(spec: str) -> tuple[str, ...]:
    if spec == "all":
        return SHIFTS
    if spec in ("up", "down"):
        return SHIFTS[:5] if spec == "up" else SHIFTS[5:]
    return tuple(s.strip() for s in spec.split(","))


def reward_weights(spec: str) -> RewardWeights:
    """RewardWeights from 'name=value,...' overrides of the defaults."""
    values = {}
    for item in filter(None, (part.strip() for part in spec.split(","))):
        name, _, value = item.partition("=")
        if name not in {f.name for f in dataclasses.fields(RewardWeights)}:
            raise SystemExit(f"--reward: unknown weight {name!r}; known: "
                             f"{', '.join(f.name for f in dataclasses.fields(RewardWeights))}")
        values[name] = float(value)
    return RewardWeights(**values)


def load_hyperparams(args: Args) -> dict[str, Any]:
    folder = Path(__file__).parent / "agents" / "hyperparams"
    residual_file = folder / f"{args.algo}_residual.yml"
    default = residual_file if args.residual and residual_file.exists() else folder / f"{args.algo}.yml"
    if args.agent == "scratch":
        default = folder / f"{args.algo}_scratch.yml"
    if args.plan_only:
        default = folder / f"{args.algo}_plan.yml"
    path = Path(args.hyperparams or default)
    hp = dict(yaml.safe_load(path.read_text())["DDCTShift-v0"])
    hp.pop("n_timesteps", None)
    hp["normalize"] = ast.literal_eval(hp.get("normalize", "{}")) if isinstance(hp.get("normalize"), str) else {}
    hp.setdefault("env_kwargs", {})
    if isinstance(hp.get("policy_kwargs"), str):  # rl-zoo3 writes them as Python expressions
        hp["policy_kwargs"] = eval(hp["policy_kwargs"], {"__builtins__": {}, "dict": dict})
    return hp


class Validation:
    """Runs the current policy on a fixed validation set and logs evaluate.py's metrics, and
    ``below_front``: the friction work saved against the paper controller's front on the same
    set at the policy's mean peak jerk (the issue's target measure, as ``evaluate.py --front``)."""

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


def main(argv: list[str] | None = None) -> None:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    args = parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    hp = load_hyperparams(args)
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
    preset_weights = ",".join(f"{k}={v}" for k, v in preset.get("reward_weights", {}).items())
    env_kwargs["reward_weights"] = reward_weights(",".join(filter(None, (preset_weights, args.reward))))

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
              "shaping": {"peak_jerk_weight": args.peak_jerk_weight, "over_jerk_weight": args.over_jerk_weight},
              "agent": args.agent, "curriculum": curriculum_name, "comfort_reward_weights": comfort_weights,
              "seed": args.seed, "args": dataclasses.asdict(args),
              "command": " ".join(["python", "train.py", *(argv if argv is not None else sys.argv[1:])])}
    if args.residual_planner:
        planner_config = json.loads((Path(args.residual_planner) / "config.json").read_text())
        if not planner_config.get("plan_only"):
            raise SystemExit(f"--residual-planner: {args.residual_planner} is not a plan agent (train.py --plan-only)")
        config.update(residual_planner=str(args.residual_planner), residual_tempo=planner_config["residual_tempo"],
                      residual_release=planner_config["residual_release"])
    wrap = residual_wrapper(config)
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
    algo = _algo_class(args.algo)
    if args.resume:
        resume = Path(args.resume)
        # CheckpointCallback writes <algo>_<n>_steps.zip beside <algo>_vecnormalize_<n>_steps.pkl.
        norm_name = resume.name.replace(f"{args.algo}_", f"{args.algo}_vecnormalize_", 1).replace(".zip", ".pkl")
        norm_path = resume.with_name(norm_name)
        if not norm_path.exists():
            raise SystemExit(f"--resume: no normalization statistics {norm_path} beside the checkpoint")
        vecnorm = VecNormalize.load(str(norm_path), monitored)
        model = algo.load(resume, env=vecnorm, device="cpu")
        print(f"resumed from {resume} at {model.num_timesteps} steps")
    else:
        vecnorm = VecNormalize(monitored, gamma=hp.get("gamma", 0.99), **normalize)
        model = algo(policy, vecnorm, seed=args.seed, device="cpu", verbose=0, **hp)
    model.set_logger(configure(str(out), ["stdout", "csv", "tensorboard"]))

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

    callbacks: list[BaseCallback] = [ValidationCallback(), *([curriculum] if curriculum else [])]
    if args.checkpoint_freq:
        callbacks.append(CheckpointCallback(max(args.checkpoint_freq // n_envs, 1), str(out / "checkpoints"),
                                            name_prefix=args.algo, save_vecnormalize=True))
    start_steps = model.num_timesteps
    t0 = time.perf_counter()
    model.learn(total_timesteps=max(args.total_timesteps - start_steps, 1), callback=CallbackList(callbacks),
                progress_bar=args.progress_bar, reset_num_timesteps=not args.resume)
    wall = time.perf_counter() - t0
    steps = model.num_timesteps - start_steps

    model.save(out / "model.zip")
    vecnorm.save(str(out / "vecnormalize.pkl"))
    final = validation(model, vecnorm) if args.eval_freq else {}
    config["timing"] = {"steps": int(steps), "wall_s": wall, "steps_per_s": steps / max(wall, 1e-9),
                        "env_s": env_seconds, "env_share": env_seconds / max(wall, 1e-9),
                        "total_timesteps": int(model.num_timesteps)}
    config["validation"] = final
    (out / "config.json").write_text(json.dumps(config, indent=1, default=str) + "\n")
    plot_learning_curve(out)
    print(f"trained {steps} steps in {wall:.0f} s ({steps / max(wall, 1e-9):.0f} steps/s, "
          f"env {100 * env_seconds / max(wall, 1e-9):.0f} % of the time); wrote {out}")
    if final:
        print("validation:", json.dumps({k: round(v, 3) for k, v in final.items()}))


def plot_learning_curve(out: Path) -> None:
    from agents.curves import plot

    plot([out], out / "learning_curve.png")


if __name__ == "__main__":
    main()
