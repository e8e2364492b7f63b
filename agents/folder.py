"""The agent folder and the run folder: every file name they hold, and their pickle-free saves.

An agent folder holds

- ``config.json``: what the agent is (``agents.config.RunConfig.to_json``, or a gated agent's);
- ``policy.pth``: the SB3 policy's ``state_dict`` (tensors only);
- ``normalization.json``: the observation and return normalization statistics;
- ``model.zip`` (optional): SB3's own format, for ``PPO.load``; this project never opens it.

A run folder (``train.py --out``) is an agent folder plus ``training_state.pth`` (optimizer
states and counters, for ``--resume``), ``progress.csv`` (``progress.trimmed.csv``: rows a resume
logged again), TensorBoard logs, ``learning_curve.png``, ``traceback.txt`` after a failure, and
``checkpoints/``: per checkpoint ``<algo>_<n>_steps.pth``, ``.state.pth``,
``<algo>_vecnormalize_<n>_steps.json`` and SB3's ``<algo>_<n>_steps.zip``.

Every other module asks this one for a file's name. Output folders of any command are
checked, cleared and locked here too.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CONFIG_FILE = "config.json"
POLICY_FILE = "policy.pth"
NORMALIZATION_FILE = "normalization.json"
TRAINING_STATE_FILE = "training_state.pth"
SB3_MODEL_FILE = "model.zip"
LEGACY_NORMALIZATION_FILE = "vecnormalize.pkl"  # SB3's pickled VecNormalize, beside a legacy model.zip
PROGRESS_FILE = "progress.csv"
TRIMMED_PROGRESS_FILE = "progress.trimmed.csv"
TRACEBACK_FILE = "traceback.txt"
LEARNING_CURVE_FILE = "learning_curve.png"
CHECKPOINTS_DIR = "checkpoints"
# The files that make an agent of a run, or of one of its checkpoints.
AGENT_FILES = (CONFIG_FILE, POLICY_FILE, NORMALIZATION_FILE)


class AgentFormatError(ValueError):
    """An agent folder that cannot be loaded as it is (the message says what and how to fix it)."""


@dataclass(frozen=True)
class SaveFiles:
    """The files of one save of a model: the end of a run, or one of its checkpoints."""

    policy: Path
    state: Path
    normalization: Path
    sb3: Path


class RunFolder:
    """A train.py run folder (also an agent folder): its files by what they hold."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.config = self.path / CONFIG_FILE
        self.progress = self.path / PROGRESS_FILE
        self.traceback = self.path / TRACEBACK_FILE
        self.learning_curve = self.path / LEARNING_CURVE_FILE
        self.checkpoints_dir = self.path / CHECKPOINTS_DIR

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def final(self) -> SaveFiles:
        """The model saved at the end of the run (or at its interruption)."""
        return SaveFiles(self.path / POLICY_FILE, self.path / TRAINING_STATE_FILE, self.path / NORMALIZATION_FILE,
                         self.path / SB3_MODEL_FILE)

    def checkpoint(self, algo: str, steps: int) -> SaveFiles:
        """The checkpoint at ``steps`` env steps: SB3's names for its zip, and the pickle-free files beside it."""
        stem = self.checkpoints_dir / f"{algo}_{steps}_steps"
        return SaveFiles(stem.with_suffix(".pth"), stem.with_suffix(".state.pth"),
                         self.checkpoints_dir / f"{algo}_vecnormalize_{steps}_steps.json", stem.with_suffix(".zip"))

    def checkpoint_steps(self, algo: str) -> list[int]:
        """The env steps of the run's pickle-free checkpoints, ascending."""
        found = []
        for policy in self.checkpoints_dir.glob(f"{algo}_*_steps.pth"):
            match = re.fullmatch(rf"{re.escape(algo)}_(\d+)_steps", policy.stem)
            if match:
                found.append(int(match.group(1)))
        return sorted(found)

    def describe_saves(self, algo: str) -> str:
        """What ``latest_save`` looks for, for an error message."""
        return (f"{POLICY_FILE} with {TRAINING_STATE_FILE}, or {CHECKPOINTS_DIR}/{algo}_<n>_steps.pth with "
                ".state.pth")

    def read_config(self) -> dict[str, Any]:
        return read_config(self.config)

    def write_config(self, config: dict[str, Any]) -> None:
        atomic_write_text(self.config, json.dumps(config, indent=1, default=str) + "\n")

    def trim_progress(self, steps: int) -> int:
        """Move the rows of ``progress.csv`` logged after ``steps`` env steps (a resume from an
        earlier save logs those steps again) to ``progress.trimmed.csv`` beside it; their number."""
        path = self.progress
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
            side = path.with_name(TRIMMED_PROGRESS_FILE)
            with open(side, "a", newline="") as f:
                csv.writer(f, lineterminator="\n").writerows(([] if side.stat().st_size else [rows[0]]) + moved)
            tmp = path.with_name(path.name + ".tmp")
            with open(tmp, "w", newline="") as f:
                csv.writer(f, lineterminator="\n").writerows([rows[0], *kept])
            os.replace(tmp, path)
        return len(moved)

    def _saves(self, algo: str) -> list[tuple[float, SaveFiles]]:
        """The run's pickle-free saves, newest first, as (steps, files). The model saved at the end
        keeps its steps in its training state; one that cannot be read counts as the newest."""
        saves: list[tuple[float, int, SaveFiles]] = [(steps, 0, self.checkpoint(algo, steps))
                                                     for steps in self.checkpoint_steps(algo)]
        final = self.final()
        if final.policy.exists() and final.state.exists():
            state = _readable_state(final.state)
            saves.append((float("inf") if state is None else state["num_timesteps"], 1, final))
        saves = [s for s in saves if s[2].policy.exists() and s[2].state.exists()]
        return [(steps, files) for steps, _, files in sorted(saves, key=lambda s: s[:2], reverse=True)]

    def latest_save(self, algo: str) -> tuple[int, SaveFiles, dict[str, Any]] | None:
        """(steps, files, training state) of the run's latest pickle-free save: its checkpoints and
        the model saved at its end (or interruption); None if there is none. A latest save that
        cannot be read is an ``AgentFormatError`` naming it and the newest intact save."""
        saves = self._saves(algo)
        for position, (_, files) in enumerate(saves):
            state = _readable_state(files.state)
            if state is None:
                continue
            if position == 0:
                return state["num_timesteps"], files, state
            broken = saves[0][1]
            raise AgentFormatError(f"{broken.state} is truncated or not a training state file; the newest intact "
                                   f"save is {files.policy.relative_to(self.path)} at {state['num_timesteps']} steps: "
                                   f"move {broken.state.name} and {broken.policy.name} out of the way to resume "
                                   "from it")
        if saves:
            raise AgentFormatError(f"{saves[0][1].state} is truncated or not a training state file, and no earlier "
                                   "save of this run is intact: start the run again")
        return None


# ---------------------------------------------------------------------------------------------
# Reading and writing files


def read_json(path: Path) -> Any:
    """A JSON file's data; ``AgentFormatError`` naming the file for one that cannot be read, is
    not JSON, nests too deep to parse or holds a key twice (which JSON leaves undefined)."""
    def unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ValueError(f"key(s) {twice} given twice")
        return dict(pairs)

    try:
        return json.loads(Path(path).read_text(), object_pairs_hook=unique)
    except RecursionError:
        raise AgentFormatError(f"{path}: nests too deep to read; fix or rewrite the file") from None
    except (OSError, ValueError) as e:
        raise AgentFormatError(f"{path}: not a readable JSON file ({type(e).__name__}: {e}); fix or rewrite "
                               "it") from None


def plain_data(data: Any, what: str) -> Any:
    """``data`` as JSON data (numbers, strings, booleans, None, lists, string-keyed dicts; tuples
    become lists); ``ValueError`` naming ``what`` for anything else."""
    if data is None or type(data) in (bool, int, float, str):
        return data
    if isinstance(data, list | tuple):
        return [plain_data(v, what) for v in data]
    if isinstance(data, dict) and all(isinstance(k, str) for k in data):
        return {k: plain_data(v, what) for k, v in data.items()}
    raise ValueError(f"{what} holds {data!r}, not plain data")


def read_config(path: Path) -> dict[str, Any]:
    config = read_json(path)
    if not isinstance(config, dict):
        raise AgentFormatError(f"{path}: must hold a JSON object")
    return config


def read_yaml(path: Path, what: str) -> Any:
    """A YAML file's data, parsed safely (never evaluated); ``ValueError`` naming the file and
    ``what`` it is for one that cannot be read or is not YAML."""
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as e:
        raise ValueError(f"{path}: cannot read the {what} ({e})") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``path`` through a temporary file beside it, so that it is never half written."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _atomic_torch_save(obj: Any, path: Path) -> None:
    import torch

    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_policy(model: Any, path: Path) -> None:
    """The model's policy state_dict (tensors only)."""
    _atomic_torch_save(model.policy.state_dict(), path)


def read_weights(path: Path) -> dict[str, Any]:
    """A state_dict file, read as tensors only (no code runs)."""
    import torch

    if not path.is_file():
        raise AgentFormatError(f"{path}: missing (the policy weights)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise AgentFormatError(f"{path}: not a plain tensor file (torch.load with weights_only=True refused it: "
                               f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    if not (isinstance(state, dict) and all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                            for k, v in state.items())):
        raise AgentFormatError(f"{path}: not a state_dict (a dict of named tensors)")
    return state


def save_training_state(model: Any, path: Path, **extra: int) -> None:
    """What ``--resume`` needs beyond the policy: optimizer states, torch variables (SAC's
    entropy coefficient), step counters and ``extra`` integers. Tensors and numbers only."""
    from stable_baselines3.common.save_util import recursive_getattr

    _, variables = model._get_torch_save_params()
    params = {n: s for n, s in model.get_parameters().items() if n != "policy"}
    state = {"num_timesteps": int(model.num_timesteps), "n_updates": int(getattr(model, "_n_updates", 0)),
             "episode_num": int(getattr(model, "_episode_num", 0)), "params": params,
             "variables": {n: recursive_getattr(model, n).detach().clone() for n in variables},
             "extra": {k: int(v) for k, v in extra.items()}}
    _atomic_torch_save(state, path)


def read_training_state(path: Path) -> dict[str, Any]:
    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise AgentFormatError(f"{path}: not a training state file ({type(e).__name__})") from None
    if not (isinstance(state, dict) and isinstance(state.get("num_timesteps"), int)):
        raise AgentFormatError(f"{path}: not a training state file")
    return state


def _readable_state(path: Path) -> dict[str, Any] | None:
    try:
        return read_training_state(path)
    except AgentFormatError:
        return None


def restore_training_state(model: Any, policy_path: Path, state: dict[str, Any]) -> None:
    """Set a freshly built SB3 model to a saved policy and training state (``--resume``)."""
    from stable_baselines3.common.save_util import recursive_setattr

    model.set_parameters({"policy": read_weights(policy_path), **state["params"]}, exact_match=True, device="cpu")
    for name, value in state["variables"].items():
        recursive_setattr(model, f"{name}.data", value.data)
    model.num_timesteps = state["num_timesteps"]
    model._n_updates = state.get("n_updates", 0)
    model._episode_num = state.get("episode_num", 0)


def copy_agent(source: Path, target: Path) -> None:
    """Copy the files that make an agent (``AGENT_FILES``) from one folder into another."""
    for name in AGENT_FILES:
        shutil.copyfile(Path(source) / name, Path(target) / name)


# ---------------------------------------------------------------------------------------------
# Output folders (train.py --out, evaluate.py --out)


def check_out_folder(path: Path, flag: str) -> None:
    """Refuse an output folder that cannot be one: a file, or a path below a file."""
    path = Path(path)
    for part in (path, *path.parents):
        if part.exists():
            if not part.is_dir():
                what = "is a file" if part == path else f"lies below the file {part}"
                raise ValueError(f"{flag} {path} {what}, not a folder: choose another {flag}")
            return


def check_clearable(path: Path, flag: str, keep: tuple[Path, ...] = ()) -> None:
    """Refuse to clear ``path`` (``flag`` --overwrite) where its loss would hurt beyond the
    output: the current directory or one above it, the home directory, a git checkout, or a
    folder holding any of ``keep`` (the inputs of the same command)."""
    root = Path(path).resolve()
    cwd, home = Path.cwd().resolve(), Path.home().resolve()
    if root in (cwd, home, Path(root.anchor)) or root in cwd.parents or (root / ".git").exists():
        raise ValueError(f"{flag} {path}: refusing to clear the current directory, one above it, the home "
                         "directory or a git checkout; choose a dedicated output folder")
    for k in keep:
        held = Path(k).resolve()
        if held == root or root in held.parents:
            raise ValueError(f"{flag} {path}: refusing to clear it, it holds {k}, an input of this command; "
                             f"choose another {flag} or move the input out of it")


def clear_folder(path: Path, flag: str, keep: tuple[Path, ...] = ()) -> None:
    """Delete everything inside ``path`` after ``check_clearable``."""
    check_clearable(path, flag, keep)
    for child in Path(path).resolve().iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()


# Output folders this process holds locked: resolved path -> the open folder's descriptor.
_LOCKS: dict[Path, int] = {}


def lock_folder(path: Path, flag: str) -> None:
    """Create ``path`` and take an exclusive lock on it for this process (``flock`` on the
    folder itself, so that clearing its contents keeps it): a second command writing into
    the same output folder is refused instead of mixing its files with this one's."""
    import fcntl

    root = Path(path).resolve()
    if root in _LOCKS:
        return
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise ValueError(f"{flag} {path}: another run is writing into this folder; wait for it to end or choose "
                         f"another {flag}") from None
    _LOCKS[root] = fd


def unlock_folder(path: Path) -> None:
    """Release ``lock_folder``'s lock (closing the descriptor releases it)."""
    fd = _LOCKS.pop(Path(path).resolve(), None)
    if fd is not None:
        os.close(fd)
