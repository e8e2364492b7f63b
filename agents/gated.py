"""A pedal-gated agent: one policy for power-off shifts, another for power-on shifts, and
optionally one for power-off downshifts into first gear and one for power-on downshifts with the
pedal deep down.

A transmission is calibrated separately for power-off shifts (the driver's foot off, or nearly
off, the pedal) and power-on shifts, and per gear pair, because they ask for different things.
With the pedal down a shift must hand a large torque over without a jerk. With it released only
the engine's speed must be brought to the new gear's, and the smooth way is a lock without a
step in the clutch's torque. The downshift into
first gear is the exception: it comes at walking speed, where the engine turns barely above its
stall speed in first, so on a climb it races the stall and the new gear must lock early. A gated
agent holds two or three trained agent folders and, at every step, acts with

- ``power_off_first`` (if the folder has one) where the pedal is below ``first_pedal_below``
  (``pedal_below`` unless the config says) and the new gear's overall ratio (observation
  ``ratio_new``) is within 1 % of ``first_gear_ratio``;
- ``power_off`` on the other shifts with the pedal below ``pedal_below``;
- ``power_on_down`` (if the folder has one) on downshifts (observation ``ratio_new`` above
  ``ratio_old``) with the pedal at or above ``down_pedal_min``: the engine must flare while the
  off-going clutch breaks away under a large torque, which a control unit calibrates apart;
- ``power_on`` elsewhere.

The pedal and the gear pair are constant through a shift, so each shift is driven by one expert
from start to end.

An agent folder of this kind, which ``evaluate.py --policy`` and ``agents.loading.load_agent``
take like any other, holds

- ``config.json``: ``{"agent": "gated", "pedal_below": 0.1, "algo": ..., "env_kwargs":
  {"action_mode": ...}}``, with ``"first_gear_ratio"`` (gear x final drive) when it has a third
  expert;
- ``power_off/``, ``power_on/`` and optionally ``power_off_first/`` and ``power_on_down/``
  (with ``"down_pedal_min"`` in the config): agent folders of
  ``train.py``'s format (their ``config.json``, ``policy.pth`` and ``normalization.json``), of a
  kind that acts on the env directly (no env wrapper) in the same action mode.

Write one from agent folders (they are copied in, so that the folder stands alone) with

    python -m agents.gated OUT --power-off FOLDER --power-on FOLDER [--power-off-first FOLDER]
        [--power-on-down FOLDER [--down-pedal-min 0.4]] [--pedal-below 0.1]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from agents.folder import AGENT_FILES, CONFIG_FILE, AgentFormatError, atomic_write_text, read_config
from agents.sb3_loading import acting_env_kwargs, load_sb3_agent
from ddct_gym import observation as ob
from ddct_gym.params import DDCTParams, real_number
from ddct_gym.rollout import PEDAL_BANDS, POWER_OFF_PEDAL

GATED = "gated"
POWER_OFF, POWER_ON, POWER_OFF_FIRST, POWER_ON_DOWN = "power_off", "power_on", "power_off_first", "power_on_down"
PEDAL_BELOW = POWER_OFF_PEDAL  # the default gate: where evaluate.py's groups.csv splits power-off shifts off
DOWN_PEDAL_MIN = PEDAL_BANDS[1][1]  # the default: where groups.csv's middle pedal band starts
FIRST_GEAR_RATIO = DDCTParams().ratio(1)  # the nominal car's overall first-gear ratio
RATIO_TOLERANCE = 0.01  # relative: gear ratios of one gearbox lie much further apart
MAX_RATIO = 100.0  # overall ratios of cars lie far below (the nominal first gear is about 14)
PEDAL, RATIO_NEW, RATIO_OLD = ob.SHIFT_INDEX["pedal"], ob.SHIFT_INDEX["ratio_new"], ob.SHIFT_INDEX["ratio_old"]
# One column each in every action mode, the pedal unscaled.
assert ob.INDEX["pedal"] == PEDAL and ob.SCALE[PEDAL] == ob.SHIFT_SCALE[PEDAL] == 1.0
assert ob.INDEX["ratio_new"] == RATIO_NEW and ob.SCALE[RATIO_NEW] == ob.SHIFT_SCALE[RATIO_NEW]
assert ob.INDEX["ratio_old"] == RATIO_OLD and ob.SCALE[RATIO_OLD] == ob.SHIFT_SCALE[RATIO_OLD]


class GatedPolicy:
    """``predict`` of ``power_off`` where the observation's pedal is below ``pedal_below``, else of
    ``power_on``; with a ``power_off_first`` expert, of that one on power-off shifts into the gear
    whose overall ratio is ``first_gear_ratio``; with a ``power_on_down`` expert, of that one on
    downshifts with the pedal at or above ``down_pedal_min``."""

    def __init__(self, power_off: Any, power_on: Any, pedal_below: float = PEDAL_BELOW,
                 power_off_first: Any = None, first_gear_ratio: float = FIRST_GEAR_RATIO,
                 power_on_down: Any = None, down_pedal_min: float = DOWN_PEDAL_MIN,
                 first_pedal_below: float | None = None) -> None:
        self.power_off, self.power_on, self.pedal_below = power_off, power_on, float(pedal_below)
        self.power_off_first, self.first_gear_ratio = power_off_first, float(first_gear_ratio)
        self.power_on_down, self.down_pedal_min = power_on_down, float(down_pedal_min)
        self.first_pedal_below = self.pedal_below if first_pedal_below is None else float(first_pedal_below)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        off = obs[..., PEDAL] < self.pedal_below
        choice = np.where(off, 0, 1)  # index into the experts below
        experts = [self.power_off, self.power_on]
        if self.power_off_first is not None:
            ratio = obs[..., RATIO_NEW].astype(float) * ob.SHIFT_SCALE[RATIO_NEW]
            low = obs[..., PEDAL] < self.first_pedal_below
            first = low & (np.abs(ratio - self.first_gear_ratio) <= RATIO_TOLERANCE * self.first_gear_ratio)
            choice = np.where(first, len(experts), choice)
            experts.append(self.power_off_first)
        if self.power_on_down is not None:
            down = (obs[..., RATIO_NEW] > obs[..., RATIO_OLD]) & (obs[..., PEDAL] >= self.down_pedal_min)
            choice = np.where(down, len(experts), choice)
            experts.append(self.power_on_down)
        used = np.unique(choice)
        if len(used) == 1:  # one expert for the whole batch (always so for a single env)
            return np.asarray(experts[used[0]].predict(obs, deterministic=deterministic)[0], dtype=np.float32), state
        # A mixed batch: each expert needed sees all of it, batched calls rather than gathers and a scatter.
        actions = {int(i): experts[i].predict(obs, deterministic=deterministic)[0] for i in used}
        return np.select([choice[..., None] == i for i in actions], list(actions.values())).astype(np.float32), state


def _number_in(value: Any, name: str, low: float, high: float, interval: str, low_allowed: bool = True) -> float:
    """``value`` as a number from ``low`` to ``high`` (``interval``: the range as text), else a ``ValueError``."""
    number = real_number(value, name)
    if not ((low <= number if low_allowed else low < number) and number <= high):
        raise ValueError(f"{name} must be a number in {interval}, got {value!r}")
    return number


def gate_settings(config: dict[str, Any]) -> dict[str, float]:
    """The gates of a gated agent's config (defaults for those it leaves out), checked; a
    ``ValueError`` names the key. The first-gear expert's pedal lies in [``pedal_below``,
    ``down_pedal_min``], so that it takes no shift from the downshift expert."""
    pedal_below = _number_in(config.get("pedal_below", PEDAL_BELOW), "pedal_below", 0.0, 1.0, "(0, 1]", False)
    down = _number_in(config.get("down_pedal_min", DOWN_PEDAL_MIN), "down_pedal_min", pedal_below, 1.0,
                      f"[pedal_below = {pedal_below:g}, 1]")
    ratio = _number_in(config.get("first_gear_ratio", FIRST_GEAR_RATIO), "first_gear_ratio", 0.0, MAX_RATIO,
                       f"(0, {MAX_RATIO:g}] (gear x final drive)", False)
    first = _number_in(config.get("first_pedal_below", pedal_below), "first_pedal_below", pedal_below, down,
                       f"[pedal_below = {pedal_below:g}, down_pedal_min = {down:g}]")
    return {"pedal_below": pedal_below, "first_gear_ratio": ratio, "down_pedal_min": down, "first_pedal_below": first}


def load_experts(folders: dict[str, Path], trust_pickles: bool = False
                 ) -> tuple[dict[str, Any], str, dict[str, Any]]:
    """(policies by name, their action mode, their configs by name) of the expert folders by name
    (``power_off``, ``power_on``, optionally ``power_off_first``), or an ``AgentFormatError`` when
    they cannot be gated: a kind that acts through an env wrapper, or experts that act under
    different env arguments."""
    policies, modes, configs = {}, {}, {}
    for name, sub in folders.items():
        if not sub.is_dir():
            raise AgentFormatError(f"{sub}: no such agent folder (a gated agent needs {POWER_OFF}/ and {POWER_ON}/)")
        policy, wrap, config = load_sb3_agent(sub, trust_pickles)
        if wrap is not None or config.get("agent") == GATED:
            raise AgentFormatError(f"{sub}: a gated agent's experts must act on the env directly (got the "
                                   f"{config.get('agent')!r} kind)")
        if policy.frame_stack > 1:  # an expert is asked only on the steps it is chosen: its stack would skip steps
            raise AgentFormatError(f"{sub}: a gated agent's experts see one observation a step (this one stacks "
                                   f"{policy.frame_stack}: frame_stack)")
        policies[name], modes[name], configs[name] = policy, acting_env_kwargs(config), config
    for name, mode in modes.items():
        if mode != modes[POWER_ON]:
            raise AgentFormatError(f"{folders[name]} and {folders[POWER_ON]} act under different env arguments "
                                   f"({mode} and {modes[POWER_ON]})")
    return policies, modes[POWER_ON].get("action_mode", "absolute"), configs


def load_gated(folder: Path, config: dict[str, Any], trust_pickles: bool = False) -> tuple[GatedPolicy, None, dict]:
    """(policy, no wrapper, config) of a gated agent folder; the config holds the experts' own
    under ``experts``."""
    try:
        gates = gate_settings(config)
    except ValueError as e:
        raise AgentFormatError(f"{folder / CONFIG_FILE}: {e}; fix the file") from None
    names = [POWER_OFF, POWER_ON]
    names += [POWER_OFF_FIRST] if "first_gear_ratio" in config else []
    names += [POWER_ON_DOWN] if "down_pedal_min" in config else []
    policies, action_mode, configs = load_experts({name: folder / name for name in names}, trust_pickles)
    full = {**config, "agent": GATED, "pedal_below": gates["pedal_below"], "env_kwargs": {"action_mode": action_mode},
            "experts": configs}
    policy = GatedPolicy(policies[POWER_OFF], policies[POWER_ON], power_off_first=policies.get(POWER_OFF_FIRST),
                         power_on_down=policies.get(POWER_ON_DOWN), **gates)
    return policy, None, full


def write_gated(out: Path, power_off: Path, power_on: Path, pedal_below: float = PEDAL_BELOW,
                power_off_first: Path | None = None, first_gear_ratio: float = FIRST_GEAR_RATIO,
                power_on_down: Path | None = None, down_pedal_min: float = DOWN_PEDAL_MIN,
                first_pedal_below: float | None = None) -> Path:
    """Write a gated agent folder at ``out`` (new or empty) from the expert folders, copied in, and
    check it by loading it."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"{out}: exists and is not an empty folder; choose a new one")
    folders = {POWER_OFF: power_off, POWER_ON: power_on}
    config: dict[str, Any] = {"agent": GATED, "pedal_below": pedal_below}
    if power_off_first is not None:
        folders[POWER_OFF_FIRST] = power_off_first
        config["first_gear_ratio"] = first_gear_ratio
    if power_on_down is not None:
        folders[POWER_ON_DOWN] = power_on_down
        config["down_pedal_min"] = down_pedal_min
    if first_pedal_below is not None:
        if power_off_first is None:
            raise ValueError("first_pedal_below needs a first-gear expert (power_off_first)")
        config["first_pedal_below"] = first_pedal_below
    gates = gate_settings(config)
    config.update({key: gates[key] for key in config if key in gates})
    _, action_mode, _ = load_experts(folders)  # refuse before anything is written
    out.mkdir(parents=True, exist_ok=True)
    for name, src in folders.items():
        (out / name).mkdir()
        for file in AGENT_FILES:
            if (src / file).is_file():
                shutil.copyfile(src / file, out / name / file)
    config.update(algo=read_config(power_on / CONFIG_FILE).get("algo"), env_kwargs={"action_mode": action_mode})
    atomic_write_text(out / CONFIG_FILE, json.dumps(config, indent=1))
    load_gated(out, read_config(out / CONFIG_FILE))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.gated", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the gated agent folder to write (new or empty)")
    parser.add_argument("--power-off", type=Path, required=True, help="the agent folder for power-off shifts")
    parser.add_argument("--power-on", type=Path, required=True, help="the agent folder for power-on shifts")
    parser.add_argument("--power-off-first", type=Path, default=None,
                        help="the agent folder for power-off downshifts into first gear (default: --power-off's)")
    parser.add_argument("--pedal-below", type=float, default=PEDAL_BELOW,
                        help=f"pedal below which a shift is power-off (default {PEDAL_BELOW})")
    parser.add_argument("--first-gear-ratio", type=float, default=FIRST_GEAR_RATIO,
                        help=f"overall first-gear ratio, gear x final drive (default {FIRST_GEAR_RATIO:g}, "
                             "the nominal car's)")
    parser.add_argument("--power-on-down", type=Path, default=None,
                        help="the agent folder for power-on downshifts with the pedal at or above --down-pedal-min "
                             "(default: --power-on's)")
    parser.add_argument("--first-pedal-below", type=float, default=None,
                        help="pedal below which --power-off-first takes downshifts into first gear (default: "
                             "--pedal-below)")
    parser.add_argument("--down-pedal-min", type=float, default=DOWN_PEDAL_MIN,
                        help=f"lowest pedal of the power-on downshift expert (default {DOWN_PEDAL_MIN:g})")
    args = parser.parse_args(argv)
    try:
        write_gated(args.out, args.power_off, args.power_on, args.pedal_below, args.power_off_first,
                    args.first_gear_ratio, args.power_on_down, args.down_pedal_min, args.first_pedal_below)
    except (ValueError, OSError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    first = f", {args.power_off_first} on power-off downshifts into first gear" if args.power_off_first else ""
    down = (f", {args.power_on_down} on downshifts at pedal {args.down_pedal_min:g} and above"
            if args.power_on_down else "")
    print(f"wrote {args.out}: {args.power_off} below pedal {args.pedal_below:g}, {args.power_on} above{first}{down}")


if __name__ == "__main__":
    main()
