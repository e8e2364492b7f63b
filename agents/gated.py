"""A pedal-gated agent: one policy for power-off shifts, another for power-on shifts.

A transmission is calibrated separately for power-off shifts (the driver's foot off, or nearly
off, the pedal) and power-on shifts, because the two ask for different things: with the pedal
released a low-speed downshift races the engine's stall, and the engine must be kept above its
stall speed by locking the new gear early; with the pedal down the same shift must hand a large
torque over without a jerk. A gated agent holds two trained agent folders and, at every step,
acts with the power-off one where the observation's pedal is below ``pedal_below`` and with the
power-on one elsewhere. The pedal is constant through a shift, so each shift is driven by one of
the two from start to end.

An agent folder of this kind, which ``evaluate.py --policy`` and ``agents.loading.load_agent``
take like any other, holds

- ``config.json``: ``{"agent": "gated", "pedal_below": 0.1, "algo": ..., "env_kwargs":
  {"action_mode": ...}}``;
- ``power_off/`` and ``power_on/``: two agent folders of ``train.py``'s format (their
  ``config.json``, ``policy.pth`` and ``normalization.json``), of a kind that acts on the env
  directly (no env wrapper) in the same action mode.

Write one from two agent folders (they are copied in, so that the folder stands alone) with

    python -m agents.gated OUT --power-off FOLDER --power-on FOLDER [--pedal-below 0.1]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ddct_gym import observation as ob
from ddct_gym.params import real_number

GATED = "gated"
POWER_OFF, POWER_ON = "power_off", "power_on"
PEDAL_BELOW = 0.1  # pedal (0..1) below which a shift counts as power-off
PEDAL = ob.SHIFT_INDEX["pedal"]
assert ob.INDEX["pedal"] == PEDAL and ob.SCALE[PEDAL] == ob.SHIFT_SCALE[PEDAL] == 1.0  # one unscaled column, every mode


class GatedPolicy:
    """``predict`` of ``power_off`` where the observation's pedal is below ``pedal_below``, else of ``power_on``."""

    def __init__(self, power_off: Any, power_on: Any, pedal_below: float = PEDAL_BELOW) -> None:
        self.power_off, self.power_on, self.pedal_below = power_off, power_on, float(pedal_below)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        off = obs[..., PEDAL] < self.pedal_below
        if off.all() or not off.any():  # one expert for the whole batch (always so for a single env)
            expert = self.power_off if off.all() else self.power_on
            return np.asarray(expert.predict(obs, deterministic=deterministic)[0], dtype=np.float32), state
        # A mixed batch: both experts see all of it, two batched calls rather than two gathers and a scatter.
        action_off, _ = self.power_off.predict(obs, deterministic=deterministic)
        action_on, _ = self.power_on.predict(obs, deterministic=deterministic)
        return np.where(off[..., None], action_off, action_on).astype(np.float32), state


def check_pedal_below(value: Any) -> float:
    """``value`` as a pedal threshold in (0, 1], else a ``ValueError``."""
    pedal = real_number(value, "pedal_below")
    if not 0.0 < pedal <= 1.0:
        raise ValueError(f"pedal_below must be a number in (0, 1], got {value!r}")
    return pedal


def load_experts(power_off: Path, power_on: Path, trust_pickles: bool = False
                 ) -> tuple[Any, Any, str, dict[str, Any]]:
    """(power-off policy, power-on policy, their action mode, their configs by name) of two agent
    folders, or an ``AgentFormatError`` when they cannot be gated: a kind that acts through an env wrapper, or
    two experts that act under different env arguments."""
    from agents.loading import AgentFormatError, acting_env_kwargs, load_agent

    experts, modes, configs = [], [], []
    for sub in (power_off, power_on):
        if not sub.is_dir():
            raise AgentFormatError(f"{sub}: no such agent folder (a gated agent needs {POWER_OFF}/ and {POWER_ON}/)")
        policy, wrap, config = load_agent(sub, trust_pickles)
        if wrap is not None or config.get("agent") == GATED:
            raise AgentFormatError(f"{sub}: a gated agent's experts must act on the env directly (got the "
                                   f"{config.get('agent')!r} kind)")
        experts.append(policy)
        modes.append(acting_env_kwargs(config))
        configs.append(config)
    if modes[0] != modes[1]:
        raise AgentFormatError(f"{power_off} and {power_on} act under different env arguments ({modes[0]} and "
                               f"{modes[1]})")
    action_mode = modes[1].get("action_mode", "absolute")
    return experts[0], experts[1], action_mode, {POWER_OFF: configs[0], POWER_ON: configs[1]}


def load_gated(folder: Path, config: dict[str, Any], trust_pickles: bool = False) -> tuple[GatedPolicy, None, dict]:
    """(policy, no wrapper, config) of a gated agent folder; the config holds the experts' own
    under ``experts``."""
    from agents.loading import AgentFormatError

    try:
        pedal_below = check_pedal_below(config.get("pedal_below", PEDAL_BELOW))
    except ValueError as e:
        raise AgentFormatError(f"{folder}: {e}") from None
    power_off, power_on, action_mode, configs = load_experts(folder / POWER_OFF, folder / POWER_ON, trust_pickles)
    full = {**config, "agent": GATED, "pedal_below": pedal_below, "env_kwargs": {"action_mode": action_mode},
            "experts": configs}
    return GatedPolicy(power_off, power_on, pedal_below), None, full


def write_gated(out: Path, power_off: Path, power_on: Path, pedal_below: float = PEDAL_BELOW) -> Path:
    """Write a gated agent folder at ``out`` (new or empty) from two agent folders, copied in, and
    check it by loading it."""
    from agents.loading import CONFIG_FILE, NORMALIZATION_FILE, POLICY_FILE, atomic_write_text, load_agent, read_config

    pedal_below = check_pedal_below(pedal_below)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"{out}: exists and is not an empty folder; choose a new one")
    _, _, action_mode, _ = load_experts(power_off, power_on)  # refuse before anything is written
    out.mkdir(parents=True, exist_ok=True)
    for name, src in ((POWER_OFF, power_off), (POWER_ON, power_on)):
        (out / name).mkdir()
        for file in (CONFIG_FILE, POLICY_FILE, NORMALIZATION_FILE):
            if (src / file).is_file():
                shutil.copyfile(src / file, out / name / file)
    config = {"agent": GATED, "pedal_below": pedal_below, "algo": read_config(power_on / CONFIG_FILE).get("algo"),
              "env_kwargs": {"action_mode": action_mode}}
    atomic_write_text(out / CONFIG_FILE, json.dumps(config, indent=1))
    load_agent(out)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.gated", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the gated agent folder to write (new or empty)")
    parser.add_argument("--power-off", type=Path, required=True, help="the agent folder for power-off shifts")
    parser.add_argument("--power-on", type=Path, required=True, help="the agent folder for power-on shifts")
    parser.add_argument("--pedal-below", type=float, default=PEDAL_BELOW,
                        help=f"pedal below which a shift is power-off (default {PEDAL_BELOW})")
    args = parser.parse_args(argv)
    try:
        write_gated(args.out, args.power_off, args.power_on, args.pedal_below)
    except (ValueError, OSError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"wrote {args.out}: {args.power_off} below pedal {args.pedal_below:g}, {args.power_on} above")


if __name__ == "__main__":
    main()
