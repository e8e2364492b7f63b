"""Train one run: ``train(cfg, folder)`` builds the env and the SB3 model a ``RunConfig`` says,
continues or starts the run in its folder (``agents.folder.RunFolder``), validates and
checkpoints it while it learns, and saves the agent at the end or at an interruption.

The env stack: the native vector env (``gym.make_vec("DDCTShift-v0", ...)``, or the preset's
env, ``RunConfig.env_id``) -> the kind's
wrapper (for the plan kind: the bandit) -> the SB3 adapter
-> a timer -> SB3's monitor -> normalization.

On SIGINT, SIGTERM or an error inside training, the model and its statistics so far are
saved, ``config.json`` marks the run unfinished, and ``RunInterruptedError`` carries the exit status.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnvWrapper

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.config import RUNTIME_FLAGS, SHIFT_ENV, RunConfig, inputs_of
from agents.folder import (
    CONFIG_FILE,
    NORMALIZATION_FILE,
    POLICY_FILE,
    TRIMMED_PROGRESS_FILE,
    AgentFormatError,
    RunFolder,
    SaveFiles,
    clear_folder,
    read_config,
    read_weights,
    restore_training_state,
    save_policy,
    save_training_state,
)
from agents.frame_stack import FRAME_STACK_KEY, frame_stack_of, widen
from agents.launch_validation import LaunchValidation
from agents.learning_curve import plot
from agents.sb3_loading import (
    Normalization,
    acting_env_kwargs,
    agent_spaces,
    algo_class,
    load_weights,
    model_frames,
    normalized_config,
)
from agents.validation import COMFORT_FLOOR, Validation
from ddct_gym.env import COMFORT_JERK
from ddct_gym.sb3 import SB3VecEnv

EPISODE_KEYS = ("friction_work", "peak_jerk", "success")


class RunError(Exception):
    """A run that cannot start or continue as asked (the message says why and what to do)."""


class RunInterruptedError(Exception):
    """Training stopped before its steps (a signal or an error); the agent so far is saved."""

    def __init__(self, message: str, exit_status: int) -> None:
        super().__init__(message)
        self.exit_status = exit_status


class _Signal(BaseException):
    """SIGINT or SIGTERM during training (a BaseException: no library's ``except Exception`` eats it)."""

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


def _interrupt(signum: int, frame: Any) -> None:
    raise _Signal(signal.Signals(signum).name)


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


def save_agent(model: Any, vecnorm: Any, files: SaveFiles, **extra: int) -> None:
    """Policy weights, normalization statistics and training state (pickle-free), then SB3's zip."""
    save_policy(model, files.policy)
    Normalization.of(vecnorm).write(files.normalization)
    save_training_state(model, files.state, **extra)
    model.save(files.sb3)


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


def init_source(folder: Path, cfg: RunConfig) -> tuple[dict[str, Any], Normalization | None]:
    """(config, normalization statistics) of the agent folder ``--init-from`` names, checked
    against this run before anything is built: the same algorithm, agent kind, action mode and
    observation layout, and valid statistics."""
    source = folder / CONFIG_FILE
    action_mode = cfg.env_kwargs["action_mode"]
    try:
        config = normalized_config(read_config(source), source)
        if config.get("algo") != cfg.algo:
            raise AgentFormatError(f"{source} holds a {config.get('algo')!r} agent, this run trains {cfg.algo}")
        mode = acting_env_kwargs(config).get("action_mode", "absolute")
        pairs = (("agent kind", config["agent"], cfg.spec.kind), ("action_mode", mode, action_mode))
        differ = [f"{what} {theirs!r} (this run: {mine!r})" for what, theirs, mine in pairs if theirs != mine]
        if not differ:
            k, theirs_k = frame_stack_of(cfg.hyperparams), frame_stack_of(config.get("hyperparams"), str(source))
            run = {"algo": cfg.algo, **cfg.spec.to_config(), "env_kwargs": {"action_mode": action_mode},
                   "env_id": cfg.env_id, "hyperparams": {FRAME_STACK_KEY: theirs_k if theirs_k == 1 else k}}
            theirs_space, mine_space = agent_spaces(config)[0], agent_spaces(run)[0]
            if theirs_space != mine_space:
                differ.append(f"observations of shape {theirs_space.shape} and frame_stack {theirs_k} (this run: "
                              f"{mine_space.shape}, frame_stack {k})" if theirs_space.shape != mine_space.shape else
                              "observations of another layout (other bounds)")
        if differ:
            raise AgentFormatError(f"{source} holds an agent with {', '.join(differ)}: its observations or actions "
                                   "would mean other things here; start from an agent of the same algo, --agent and "
                                   "--action-mode")
        norm_path = folder / NORMALIZATION_FILE
        return config, Normalization.read(norm_path) if norm_path.exists() else None
    except (AgentFormatError, ValueError) as e:
        raise RunError(f"--init-from {folder}: {e}") from None


def init_weights(model: Any, vecnorm: Any, folder: Path, config: dict[str, Any], norm: Normalization | None) -> None:
    """Start ``model`` from the policy weights and normalization statistics ``init_source`` checked;
    an agent without memory starts a run with a ``frame_stack`` acting on the current observation
    (``agents.frame_stack.widen``)."""
    try:
        path, source = folder / POLICY_FILE, str(folder / CONFIG_FILE)
        k = model_frames(model, vecnorm)
        if k > 1 and frame_stack_of(config.get("hyperparams"), source) == 1:
            state = widen(read_weights(path), model.policy.state_dict(), k)
            config = {**config, "hyperparams": {**(config.get("hyperparams") or {}), FRAME_STACK_KEY: k}}
            load_weights(model.policy, path, config, source, state)
        else:
            load_weights(model.policy, path, config, source)
        if norm is not None:
            norm.apply_to(vecnorm)
    except (AgentFormatError, ValueError, KeyError, RuntimeError) as e:
        raise RunError(f"--init-from {folder}: {e}") from None


def check_stages(schedule: Any, pedal_range: tuple[float, float]) -> None:
    """Refuse unless every stage from the schedule's current one on has a pedal in ``pedal_range``."""
    from agents.curriculum import stage_pedal_range

    for stage in schedule.stages[schedule.index:]:
        try:
            stage_pedal_range(stage, pedal_range)
        except ValueError as e:
            raise RunError(f"--pedal-min/--pedal-max: {e}; start at a later stage (--start-stage)") from None


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _curriculum(cfg: RunConfig) -> Any:
    """The curriculum callback of the run, at its start stage; None without a curriculum."""
    if not cfg.curriculum:
        return None
    from agents.curriculum import CURRICULA, make_callback

    weights = cfg.reward_weights
    comfort = dataclasses.replace(weights, **(cfg.comfort_reward_weights or {}))
    curriculum = make_callback(CURRICULA[cfg.curriculum], weights, comfort,
                               randomization=cfg.env_kwargs["randomize"] or True,
                               pedal_range=cfg.env_kwargs["pedal_range"])
    names = [stage.name for stage in CURRICULA[cfg.curriculum]]
    if cfg.args.start_stage:
        if cfg.args.start_stage not in names:
            raise RunError(f"--start-stage {cfg.args.start_stage!r} is not a stage of the curriculum "
                           f"{cfg.curriculum} ({', '.join(names)})")
        curriculum.schedule.index = names.index(cfg.args.start_stage)
    if not cfg.args.resume:
        check_stages(curriculum.schedule, cfg.env_kwargs["pedal_range"])
    return curriculum


def build_model(cfg: RunConfig) -> tuple[Any, Any, EnvTimer]:
    """(SB3 model, its VecNormalize, the env timer) of a run, from fresh weights."""
    from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor, VecNormalize

    sharded = {"workers": cfg.args.workers} if cfg.args.workers > 1 else {}
    venv = gym.make_vec(cfg.env_id, num_envs=cfg.n_envs, **cfg.env_kwargs, **sharded)
    adapter = SB3VecEnv(cfg.spec.training_env(venv), final_info_keys=(*EPISODE_KEYS, "shift_duration"))
    adapter.seed(cfg.seed)
    timer = EnvTimer(adapter)
    monitored = VecMonitor(timer, info_keywords=EPISODE_KEYS)
    vecnorm = VecNormalize(monitored, gamma=cfg.hyperparams.get("gamma", 0.99), **cfg.hyperparams["normalize"])
    k = frame_stack_of(cfg.hyperparams)
    acting = VecFrameStack(vecnorm, k) if k > 1 else vecnorm
    try:
        model = algo_class(cfg.algo)(cfg.hyperparams["policy"], acting, seed=cfg.seed, device="cpu", verbose=0,
                                     **cfg.sb3_kwargs())
    except (TypeError, ValueError) as e:
        raise RunError(f"{cfg.hyperparams_file}: {cfg.algo.upper()} does not take these hyperparameters ({e})") \
            from None
    return model, vecnorm, timer


def _resume(cfg: RunConfig, folder: RunFolder, model: Any, vecnorm: Any, curriculum: Any
            ) -> tuple[int, dict[str, Any]]:
    """Restore the run's latest save into ``model``: (its steps, the saved config.json data)."""
    out = folder.path
    try:
        stored = normalized_config(folder.read_config(), folder.config)
        saved = RunConfig.from_json(stored, folder.config)
    except AgentFormatError as e:
        raise RunError(f"--resume {out}: {e}: the run's settings cannot be checked; restore the keys, or start a "
                       "new run with --init-from") from None
    differ = saved.differences(cfg)
    if differ:
        raise RunError(f"--resume {out}: the run's settings do not follow from its flags ({', '.join(differ)} differ "
                       f"from {folder.config}; did {stored.get('hyperparams_file', 'its hyperparameter file')} "
                       "change?)")
    try:
        save = folder.latest_save(cfg.algo)
    except AgentFormatError as e:
        raise RunError(f"--resume {out}: {e}") from None
    if save is None:
        raise RunError(f"--resume {out}: no saved model or checkpoint to continue from "
                       f"({folder.describe_saves(cfg.algo)})")
    start_steps, files, state = save
    if cfg.args.total_timesteps <= start_steps:
        raise RunError(f"--total-timesteps {cfg.args.total_timesteps} is not above the {start_steps} steps the run "
                       "has taken: nothing to continue (pass a larger --total-timesteps)")
    try:
        restore_training_state(model, files.policy, state)
        Normalization.read(files.normalization).apply_to(vecnorm)
    except (AgentFormatError, ValueError, KeyError, RuntimeError) as e:
        raise RunError(f"--resume {out}: cannot restore {files.policy.name}: {e}") from None
    if curriculum is not None:
        stage = int(state.get("extra", {}).get("curriculum_stage", 0))
        curriculum.schedule.index = min(max(stage, 0), len(curriculum.schedule.stages) - 1)
        started = state.get("extra", {}).get("curriculum_stage_start")
        curriculum.stage_started_at = None if started is None else int(started)  # a ramp goes on where it was
        check_stages(curriculum.schedule, cfg.env_kwargs["pedal_range"])
    config = {**stored, "args": {**stored.get("args", {}), **{k: getattr(cfg.args, k) for k in RUNTIME_FLAGS}}}
    trimmed = folder.trim_progress(start_steps)
    print(f"resumed {out} from {files.policy.relative_to(out)} at {start_steps} steps"
          + (f" ({trimmed} later rows of progress.csv moved to {TRIMMED_PROGRESS_FILE})" if trimmed else ""))
    return start_steps, config


def _callbacks(cfg: RunConfig, folder: RunFolder, model: Any, vecnorm: Any, curriculum: Any,
               validation: Validation | LaunchValidation, config: dict[str, Any], t0: list[float]) -> list[Any]:
    """Validation every ``eval_freq`` steps (recording when it first meets ``COMFORT_FLOOR``),
    the curriculum, and checkpoints every ``checkpoint_freq`` steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    eval_freq = cfg.args.eval_freq

    class ValidationCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = model.num_timesteps + eval_freq if eval_freq else None

        def _on_step(self) -> bool:
            if self.next_at is not None and self.num_timesteps >= self.next_at:
                self.next_at += eval_freq
                metrics = validation(self.model, vecnorm)
                for k, v in metrics.items():
                    self.logger.record(f"validation/{k}", v)
                if "comfortable_at" not in config and all(metrics[k] >= v for k, v in COMFORT_FLOOR.items()):
                    config["comfortable_at"] = {"steps": int(self.num_timesteps),
                                                "wall_s": time.perf_counter() - t0[0]}
                    print(f"validation: {100 * metrics['success_rate']:.1f} % success, "
                          f"{100 * metrics['comfort_share']:.1f} % within {COMFORT_JERK:g} m/s^3 at "
                          f"{self.num_timesteps} steps, {config['comfortable_at']['wall_s'] / 60:.1f} min of training",
                          flush=True)
            return True

    class CheckpointCallback(BaseCallback):
        def __init__(self, every: int) -> None:
            super().__init__()
            self.every = every

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                folder.checkpoints_dir.mkdir(exist_ok=True)
                save_agent(self.model, vecnorm, folder.checkpoint(cfg.algo, self.num_timesteps),
                           **_extra(curriculum))
            return True

    callbacks: list[Any] = [ValidationCallback(), *([curriculum] if curriculum else [])]
    if cfg.args.checkpoint_freq:
        callbacks.append(CheckpointCallback(max(cfg.args.checkpoint_freq // cfg.n_envs, 1)))
    return callbacks


def _extra(curriculum: Any) -> dict[str, int]:
    """The curriculum's place, saved with the training state: its stage, and the step it began at."""
    if curriculum is None:
        return {}
    started = curriculum.stage_started_at
    return {"curriculum_stage": curriculum.schedule.index,
            **({} if started is None else {"curriculum_stage_start": int(started)})}


def train(cfg: RunConfig, folder: RunFolder | None = None) -> dict[str, Any]:
    """Train the run ``cfg`` describes into ``folder`` (default: its ``--out``), continuing it
    with ``cfg.args.resume``; the run's config.json data at the end. ``RunError`` when the run
    cannot start, ``RunInterruptedError`` after saving a run that stopped early."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import Logger, make_output_format

    torch.set_num_threads(cfg.args.torch_threads)
    folder = folder or RunFolder(cfg.args.out)
    out = folder.path
    init = init_source(Path(cfg.args.init_from), cfg) if cfg.args.init_from else None
    curriculum = _curriculum(cfg)
    model, vecnorm, timer = build_model(cfg)
    if cfg.args.resume:
        start_steps, config = _resume(cfg, folder, model, vecnorm, curriculum)
    else:
        if init is not None:
            init_weights(model, vecnorm, Path(cfg.args.init_from), *init)
            if cfg.args.init_log_std is not None:
                with torch.no_grad():
                    model.policy.log_std.fill_(cfg.args.init_log_std)
        if cfg.args.overwrite and out.is_dir() and any(out.iterdir()):
            try:
                clear_folder(out, "--out", keep=inputs_of(cfg.args))
            except ValueError as e:
                raise RunError(str(e)) from None
        out.mkdir(parents=True, exist_ok=True)
        start_steps, config = 0, cfg.to_json()
    session = {"command": cfg.command, "started": _now(), "start_steps": start_steps, "status": "running"}
    config.update(finished=False, status="running", sessions=[*config.get("sessions", []), session])
    folder.write_config(config)
    model.set_logger(Logger(folder=str(out), output_formats=[make_output_format("stdout", str(out)),
                                                             _csv_log(folder.progress),
                                                             make_output_format("tensorboard", str(out))]))
    validation = Validation(cfg.env_kwargs, cfg.spec.wrapper()) if cfg.env_id == SHIFT_ENV \
        else LaunchValidation(cfg.env_kwargs)
    t0 = [time.perf_counter()]
    callbacks = _callbacks(cfg, folder, model, vecnorm, curriculum, validation, config, t0)

    handlers: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    stopped: tuple[str, int, str] | None = None  # (what, exit status, detail)
    t0[0] = time.perf_counter()
    try:
        model.learn(total_timesteps=cfg.args.total_timesteps - start_steps, callback=CallbackList(callbacks),
                    progress_bar=cfg.args.progress_bar, reset_num_timesteps=not cfg.args.resume)
    except _Signal as e:
        stopped = (e.signame, 128 + int(getattr(signal, e.signame)), "")
    except KeyboardInterrupt:
        stopped = ("SIGINT", 130, "")
    except Exception as e:
        stopped = ("error", 1, f"{type(e).__name__}: {e}")
        folder.traceback.write_text(traceback.format_exc())
    finally:
        for s in handlers:  # no second interruption while saving
            signal.signal(s, signal.SIG_IGN)
    try:
        wall = time.perf_counter() - t0[0]
        steps = model.num_timesteps - start_steps
        save_agent(model, vecnorm, folder.final(), **_extra(curriculum))
        final = validation(model, vecnorm) if cfg.args.eval_freq and stopped is None else {}
        config["timing"] = {"steps": int(steps), "wall_s": wall, "steps_per_s": steps / max(wall, 1e-9),
                            "env_s": timer.seconds, "env_share": timer.seconds / max(wall, 1e-9),
                            "total_timesteps": int(model.num_timesteps)}
        if cfg.spec.shift_steps:  # one step is one whole shift: its rate is the shifts' rate
            config["timing"]["shifts_per_s"] = config["timing"]["steps_per_s"]
        status = "finished" if stopped is None else ("failed" if stopped[0] == "error" else "interrupted")
        session.update(status=status, ended=_now(), steps=int(steps), wall_s=wall)
        config.update(finished=stopped is None, status=status)
        if stopped is None:
            config["validation"] = final
            config.pop("interruption", None)
        else:
            config["interruption"] = {"by": stopped[0], "at_steps": int(model.num_timesteps), "error": stopped[2]}
        folder.write_config(config)
        model.logger.close()
        try:
            plot([folder.path], folder.learning_curve)
        except Exception as e:  # a figure never fails a run
            print(f"train.py: {folder.learning_curve.name} not drawn ({type(e).__name__}: {e})", file=sys.stderr)
    finally:
        for s, previous in handlers.items():
            signal.signal(s, previous)
    if stopped is not None:
        what = f"interrupted by {stopped[0]}" if stopped[0] != "error" else \
            f"training failed ({stopped[2]}; traceback in {folder.traceback})"
        raise RunInterruptedError(f"{what} at {model.num_timesteps} steps; saved the model to {out}, unfinished; "
                                  f"continue with python train.py --resume {out}", stopped[1])
    _report(cfg, config, steps, wall, timer, final, out)
    return config


def _report(cfg: RunConfig, config: dict[str, Any], steps: int, wall: float, timer: EnvTimer,
            final: dict[str, float], out: Path) -> None:
    unit = "shifts" if cfg.spec.shift_steps else "steps"
    print(f"trained {steps} {unit} in {wall:.0f} s ({steps / max(wall, 1e-9):.0f} {unit}/s, "
          f"env {100 * timer.seconds / max(wall, 1e-9):.0f} % of the time); wrote {out}")
    if final:
        print("validation:", json.dumps({k: round(v, 3) for k, v in final.items()}))
    if cfg.args.eval_freq:
        met = config.get("comfortable_at")
        print(f"comfortable ({COMFORT_FLOOR['success_rate']:.0%} success, {COMFORT_FLOOR['comfort_share']:.0%} within "
              f"{COMFORT_JERK:g} m/s^3 on the validation): "
              + (f"first at {met['steps']} steps, {met['wall_s'] / 60:.1f} min" if met else "not reached"))


def finished(run: Path) -> bool:
    """Whether ``run`` holds a train.py run that finished."""
    try:
        return bool(read_config(Path(run) / CONFIG_FILE).get("finished"))
    except (OSError, ValueError):
        return False
