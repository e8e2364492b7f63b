"""RLlib PPO (new API stack) on DDCTShift-v0, each env runner stepping the native vector env.

    python -m agents.integrations.rllib --total-timesteps 200000 --out runs/rllib
    python -m agents.integrations.rllib --num-env-runners 2 --num-envs-per-env-runner 64 --out runs/rllib
    python evaluate.py --policy rllib:runs/rllib --suite paper

How RLlib gets the native vector env: ``gym_env_vectorize_mode="vector_entry_point"``. RLlib
registers the env creator (``make_env`` here) under a gymnasium id of its own, with
``vector_entry_point=lambda num_envs: make_env({..., "num_envs": num_envs})``, and calls
``gym.make_vec(..., vectorization_mode="vector_entry_point")``: one ``DDCTShiftVectorEnv`` per
env runner, with ``num_envs_per_env_runner`` sub-environments stepped as one batch (``--workers K``:
in K processes, ``ddct_gym.sharded``, to the same samples; not part of the saved env arguments). Two things
sit between it and RLlib, in ``NextStepAutoreset``:

* RLlib's ``SingleAgentEnvRunner`` reads the env the ``NEXT_STEP`` way (a sub-env that ended
  returns its last observation; the step after returns the first observation of its next
  episode, for an action that is ignored). The native env autoresets ``SAME_STEP``. The wrapper
  returns ``final_obs`` for an ended sub-env, and on the next step resets that sub-env again
  (``reset(options={"reset_mask": ...})``) and returns its reset observation, reward 0.
* RLlib seeds every env runner with ``seed + worker_index``; the native env gives sub-env ``i``
  ``seed + i``, so two runners would share most of their sub-envs' seeds. The wrapper turns an
  int seed into ``num_envs`` seeds drawn from ``numpy.random.SeedSequence(seed)``.

The infos RLlib gets are empty but at the end of an episode: then they hold the episode's
``success``, ``peak_jerk``, ``friction_work`` and ``shift_duration``, which a callback logs as
``env_runners/ddct/<key>`` (means over the episodes of an iteration).

``--out`` is an RLlib checkpoint (``Algorithm.from_checkpoint`` restores it) with, beside RLlib's
files, ``ddct_policy.pth`` (the policy's weights, a plain ``torch`` state dict) and
``ddct_rllib.json`` (the env arguments, the RLModule's model config, the training figures), and
``progress.csv`` (one row per iteration). ``RLlibPolicy`` reads those two files without pickle and
acts through SB3's ``predict`` interface, which is how ``evaluate.py --policy rllib:DIR`` runs
it. Any other RLlib checkpoint can be read through ``RLModule.from_checkpoint``, which unpickles
(``--trust-pickles``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from gymnasium.vector import AutoresetMode

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.flags import parse
from agents.folder import PROGRESS_FILE

POLICY_WEIGHTS = "ddct_policy.pth"
META_FILE = "ddct_rllib.json"
MODULE_ID = "default_policy"
ENV_ID = "ddct-shift-rllib"  # RLlib's name of make_env (tune.register_env)
EPISODE_INFO_KEYS = ("success", "peak_jerk", "friction_work", "shift_duration")
SCRATCH_PRESET = Path(__file__).resolve().parents[1] / "hyperparams" / "ppo_scratch_four_stages.yml"


# ---------------------------------------------------------------------------------------------
# The env as RLlib takes it


class NextStepAutoreset(gym.vector.VectorWrapper):
    """A ``SAME_STEP`` vector env (``DDCTShiftVectorEnv``) seen as a ``NEXT_STEP`` one, with
    infos only at episode ends and spread-out seeds (see the module's docstring)."""

    def __init__(self, env: gym.vector.VectorEnv, info_keys: tuple[str, ...] = EPISODE_INFO_KEYS) -> None:
        if env.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            mode = env.metadata.get("autoreset_mode")
            raise ValueError(f"NextStepAutoreset needs a SAME_STEP vector env, got {mode}")
        super().__init__(env)
        self.metadata = {**env.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.info_keys = info_keys
        self._pending = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, (int, np.integer)):
            seed = [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(int(seed)).spawn(self.num_envs)]
        self._pending[:] = False
        obs, _ = self.env.reset(seed=seed, options=options)
        return np.array(obs, copy=True), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(actions)
        obs, reward = np.array(obs, copy=True), np.array(reward, copy=True)
        terminated, truncated = np.array(terminated, copy=True), np.array(truncated, copy=True)
        pending = self._pending
        if pending.any():  # sub-envs that ended last step: start their next episode now
            fresh, _ = self.env.reset(options={"reset_mask": pending})
            obs[pending] = fresh[pending]
            reward[pending] = 0.0
            terminated[pending] = truncated[pending] = False
        ended = terminated | truncated
        out: dict[str, Any] = {}
        if ended.any():
            for i in np.flatnonzero(ended).tolist():
                obs[i] = info["final_obs"][i]
            final = info["final_info"]
            for key in self.info_keys:
                if key in final:
                    out[key], out[f"_{key}"] = np.asarray(final[key]), ended.copy()
        self._pending = ended
        return obs, reward, terminated, truncated, out


def make_env(config: dict[str, Any]) -> gym.Env | gym.vector.VectorEnv:
    """RLlib's env creator: with ``num_envs`` in ``config`` (``vector_entry_point`` mode) the native
    vector env behind ``NextStepAutoreset``, else one ``DDCTShiftEnv`` (``sync``/``async`` modes,
    where gymnasium vectorizes). The rest of ``config`` goes to the env as keyword arguments."""
    kwargs = dict(config)
    num_envs = kwargs.pop("num_envs", None)
    if num_envs is None:
        return gym.make("DDCTShift-v0", **kwargs)
    return NextStepAutoreset(gym.make_vec("DDCTShift-v0", num_envs=int(num_envs),
                                          vectorization_mode="vector_entry_point", **kwargs))


def on_episode_end(*, episode: Any, metrics_logger: Any = None, **kwargs: Any) -> None:
    """Logs the ended episode's shift figures (``env_runners/ddct/<key>``, mean per iteration)."""
    if metrics_logger is None:
        return
    info = episode.get_infos(-1)
    for key in EPISODE_INFO_KEYS:
        if key in info:
            metrics_logger.log_value(("ddct", key), float(info[key]), reduce="mean")


# ---------------------------------------------------------------------------------------------
# Training


@dataclass
class Args:
    out: str = "runs/rllib"
    """the checkpoint folder to write (refused when not empty, unless --overwrite)"""
    overwrite: bool = False
    total_timesteps: int = 200_000
    """environment steps to train for (RLlib iterations until at least this many)"""
    num_env_runners: int = 1
    """remote env runners (Ray actors, 1 CPU each); 0: sample in the driver"""
    num_envs_per_env_runner: int = 64
    """sub-environments of each env runner's native vector env"""
    workers: int = 1
    """(vector_entry_point) processes that step each env runner's vector env in shards
    (ddct_gym.sharded; the same samples); each runner then reserves this many CPUs"""
    vectorize: str = "vector_entry_point"
    """gym_env_vectorize_mode: vector_entry_point (the native vector env), or sync/async (gymnasium
    vectorizes single DDCTShiftEnv's), for comparison"""
    rollout_fragment_length: int = 64
    """steps per sub-env per sample (SB3's n_steps): a train batch is runners x envs x this"""
    minibatch_size: int = 1024
    num_epochs: int = 5
    lr: float = 3e-4
    gamma: float = 0.995
    lambda_: float = 0.95
    clip_param: float = 0.2
    entropy_coeff: float = 0.0
    vf_clip_param: float = 1e6
    """RLlib clips the value loss at this (its default 10 is far below the returns here, which are
    not normalized)"""
    hiddens: str = "128,128"
    """fully connected layers of the policy and of the (separate) value network"""
    activation: str = "tanh"
    seed: int = 1
    env_config: str = ""
    """JSON object of env arguments (default: the scratch preset's: shift action mode, randomized
    cars, progress potential)"""
    num_cpus: int = 0
    """CPUs of a local Ray instance (0: all; ignored when joining a cluster through RAY_ADDRESS)"""
    torch_threads: int = 1


def parse_args(argv: list[str] | None = None) -> Args:
    args, parser = parse(Args, argv, "python -m agents.integrations.rllib", __doc__)
    if args.vectorize not in ("vector_entry_point", "sync", "async"):
        parser.error(f"--vectorize must be vector_entry_point, sync or async, got {args.vectorize!r}")
    if args.workers < 1 or args.workers > args.num_envs_per_env_runner:
        parser.error(f"--workers must be in [1, --num-envs-per-env-runner], got {args.workers}")
    if args.workers > 1 and args.vectorize != "vector_entry_point":
        parser.error("--workers shards the native vector env: it needs --vectorize vector_entry_point")
    if args.env_config:
        try:
            if not isinstance(json.loads(args.env_config), dict):
                raise ValueError("not an object")
        except ValueError as e:
            parser.error(f"--env-config must be a JSON object ({e})")
    return args


def env_config_of(args: Args) -> dict[str, Any]:
    """``--env-config``, else the env arguments of the four-stage scratch preset
    (``ppo_scratch_four_stages.yml``): the shift action mode, randomized cars, the progress potential."""
    if args.env_config:
        return json.loads(args.env_config)
    return json.loads(json.dumps(yaml.safe_load(SCRATCH_PRESET.read_text())["DDCTShift-v0"]["env_kwargs"]))


def model_config_of(args: Args) -> dict[str, Any]:
    hiddens = [int(h) for h in args.hiddens.split(",") if h.strip()]
    return {"fcnet_hiddens": hiddens, "fcnet_activation": args.activation, "vf_share_layers": False}


def ppo_config(args: Args) -> Any:
    """RLlib's ``PPOConfig`` for these arguments (new API stack, RLlib's default)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.tune.registry import register_env

    register_env(ENV_ID, make_env)
    runners = max(args.num_env_runners, 1)
    batch = runners * args.num_envs_per_env_runner * args.rollout_fragment_length
    return (
        PPOConfig()
        .environment(env=ENV_ID, env_config={**env_config_of(args),
                                             **({"workers": args.workers} if args.workers > 1 else {})})
        .env_runners(num_env_runners=args.num_env_runners, num_envs_per_env_runner=args.num_envs_per_env_runner,
                     gym_env_vectorize_mode=args.vectorize, rollout_fragment_length=args.rollout_fragment_length,
                     num_cpus_per_env_runner=args.workers)
        .training(train_batch_size_per_learner=batch, minibatch_size=min(args.minibatch_size, batch),
                  num_epochs=args.num_epochs, lr=args.lr, gamma=args.gamma, lambda_=args.lambda_,
                  clip_param=args.clip_param, entropy_coeff=args.entropy_coeff, vf_clip_param=args.vf_clip_param)
        .rl_module(model_config=DefaultModelConfig(**model_config_of(args)))
        .callbacks(on_episode_end=on_episode_end)
        .debugging(seed=args.seed)
    )


def _row(result: dict[str, Any], wall: float) -> dict[str, Any]:
    runners = result.get("env_runners", {})
    ddct = runners.get("ddct", {})
    steps = int(runners.get("num_env_steps_sampled_lifetime", 0))
    return {"iteration": int(result.get("training_iteration", 0)), "env_steps": steps, "wall_s": round(wall, 2),
            "steps_per_s": round(steps / max(wall, 1e-9), 1),
            "episode_return_mean": runners.get("episode_return_mean", math.nan),
            "episode_len_mean": runners.get("episode_len_mean", math.nan),
            **{f"ddct/{k}": ddct[k] for k in EPISODE_INFO_KEYS if k in ddct}}


def train(args: Args) -> dict[str, Any]:
    """Builds PPO, trains until ``total_timesteps`` env steps, writes the checkpoint folder; returns
    the last iteration's figures (``progress.csv``'s last row)."""
    import ray
    import torch

    out = Path(args.out).resolve()
    if out.exists() and any(out.iterdir()):
        if not args.overwrite:
            raise FileExistsError(f"--out {out} is not empty (pass --overwrite to clear it)")
        shutil.rmtree(out)
    torch.set_num_threads(args.torch_threads)
    if not ray.is_initialized():
        local = not os.environ.get("RAY_ADDRESS")
        ray.init(num_cpus=(args.num_cpus or None) if local else None, include_dashboard=False)
    algo = ppo_config(args).build_algo()
    rows: list[dict[str, Any]] = []
    try:
        t0 = time.perf_counter()
        while not rows or rows[-1]["env_steps"] < args.total_timesteps:
            rows.append(_row(algo.train(), time.perf_counter() - t0))
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in rows[-1].items()),
                  flush=True)
        out.mkdir(parents=True, exist_ok=True)
        algo.save_to_path(str(out))
        weights = algo.learner_group.get_weights([MODULE_ID])[MODULE_ID]
        torch.save({k: torch.as_tensor(np.asarray(v)) for k, v in weights.items()}, out / POLICY_WEIGHTS)
    finally:
        algo.stop()
    meta = {"format": "ddct-rllib-ppo", "env_config": env_config_of(args), "model_config": model_config_of(args),
            "args": dataclasses.asdict(args), "ray_version": ray.__version__, "training": rows[-1],
            "command": " ".join(["python -m agents.integrations.rllib", *sys.argv[1:]])}
    (out / META_FILE).write_text(json.dumps(meta, indent=1) + "\n")
    with open(out / PROGRESS_FILE, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        writer.writeheader()
        writer.writerows(rows)
    return rows[-1]


# ---------------------------------------------------------------------------------------------
# Acting: an RLlib checkpoint behind SB3's predict


class RLlibPolicy:
    """An RLlib RLModule behind SB3's ``predict(obs, state, episode_start, deterministic)``:
    a batch of observations in, a batch of actions in the env's action space out (the mean of the
    action distribution when ``deterministic``, else a sample; clipped to [-1, 1] as RLlib's env
    runners clip them)."""

    def __init__(self, module: Any, env_kwargs: dict[str, Any]) -> None:
        self.module = module.eval()
        self.env_kwargs = env_kwargs
        self.dist_cls = module.get_inference_action_dist_cls()

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        import torch
        from ray.rllib.core.columns import Columns

        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: torch.as_tensor(obs[None] if single else obs)})
            dist = self.dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
            action = (dist.to_deterministic() if deterministic else dist).sample().numpy()
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), state


def read_meta(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(env_config, the RLModule's full model config) of a ``ddct_rllib.json``, checked; a
    ``ValueError`` names the file and the key."""
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from agents.folder import read_config
    from ddct_gym.env import ACTION_MODES

    meta = read_config(path)
    env_config, model_config = meta.get("env_config"), meta.get("model_config")
    for key, value in (("env_config", env_config), ("model_config", model_config)):
        if not isinstance(value, dict):
            raise ValueError(f"{path}: {key} must be a JSON object, got {value!r}; rewrite the file with "
                             "python -m agents.integrations.rllib or fix the key")
    if env_config.get("action_mode", "absolute") not in ACTION_MODES:
        raise ValueError(f"{path}: env_config.action_mode must be one of {', '.join(ACTION_MODES)}, "
                         f"got {env_config['action_mode']!r}")
    known = [f.name for f in dataclasses.fields(DefaultModelConfig)]
    unknown = sorted(set(model_config) - set(known))
    if unknown:
        raise ValueError(f"{path}: model_config has unknown key(s) {unknown}; RLlib's DefaultModelConfig takes "
                         f"{', '.join(known[:3])}, ...")
    try:
        return env_config, dataclasses.asdict(DefaultModelConfig(**model_config))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: model_config is not an RLlib DefaultModelConfig ({e})") from None


def load_policy(folder: str | Path, trust_pickles: bool = False) -> tuple[RLlibPolicy, dict[str, Any]]:
    """(policy, the env arguments it acts under) of an RLlib checkpoint folder: from
    ``ddct_rllib.json`` and ``ddct_policy.pth`` when it has them (no pickle), else, with
    ``trust_pickles``, through ``RLModule.from_checkpoint`` (which unpickles)."""
    from agents.sb3_loading import acting_env_kwargs, layer_widths, state_mismatch
    from ddct_gym.env import ACTION_SPACE, observation_space

    try:
        from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
    except ImportError as e:
        raise ValueError(f"reading an RLlib checkpoint needs RLlib ({e}): pip install -e '.[ray]'") from None
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"no RLlib checkpoint folder {folder}")
    if (folder / META_FILE).exists() and (folder / POLICY_WEIGHTS).exists():
        from agents.folder import read_weights

        env_config, model_config = read_meta(folder / META_FILE)
        weights = read_weights(folder / POLICY_WEIGHTS)  # tensors only: a pickle in it is refused
        widths = layer_widths(weights, "encoder.actor_encoder.net.mlp.")  # before building: a large net takes long
        if widths and widths != list(model_config["fcnet_hiddens"]):
            raise ValueError(f"{folder / META_FILE}: model_config.fcnet_hiddens {model_config['fcnet_hiddens']} does "
                             f"not fit {folder / POLICY_WEIGHTS}, whose layers are {widths} wide")
        mode = env_config.get("action_mode", "absolute")
        try:
            module = DefaultPPOTorchRLModule(observation_space=observation_space(mode), action_space=ACTION_SPACE,
                                             inference_only=False, model_config=model_config)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{folder / META_FILE}: cannot build the RLModule from its model_config ({e})") from None
        mismatch = state_mismatch(module.state_dict(), weights)
        if mismatch:
            raise ValueError(f"{folder / POLICY_WEIGHTS} does not fit the RLModule {folder / META_FILE} describes: "
                             f"{mismatch}; write both with python -m agents.integrations.rllib")
        module.load_state_dict(weights, strict=True)
        acting = acting_env_kwargs({"env_kwargs": env_config})
        return RLlibPolicy(module, acting), acting
    module_dir = folder / "learner_group" / "learner" / "rl_module" / MODULE_ID
    if not module_dir.is_dir():
        raise ValueError(f"{folder} is not an RLlib algorithm checkpoint (no {module_dir.relative_to(folder)}/)")
    if not trust_pickles:
        raise ValueError(f"{folder} has no {META_FILE} and {POLICY_WEIGHTS} (written by python -m "
                         "agents.integrations.rllib); "
                         "reading its RLModule unpickles it: pass --trust-pickles")
    from ray.rllib.core.rl_module.rl_module import RLModule

    module = RLModule.from_checkpoint(module_dir)
    shift = module.observation_space.shape == observation_space("shift").shape
    acting = {"action_mode": "shift"} if shift else {}
    return RLlibPolicy(module, acting), acting


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    try:
        row = train(args)
    except FileExistsError as e:
        print(f"agents.integrations.rllib: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"trained {row['env_steps']} env steps in {row['wall_s']:.0f} s ({row['steps_per_s']:.0f} steps/s); "
          f"wrote {Path(args.out).resolve()}; evaluate with: python evaluate.py --policy rllib:{args.out}")


if __name__ == "__main__":  # run as agents.integrations.rllib, so that Ray ships its functions by reference
    from agents.integrations.rllib import main as _main

    _main()
