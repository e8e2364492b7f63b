"""Load a trained agent folder as a policy, without running any code that the folder holds.

An agent folder, as ``train.py`` writes it (its files: ``agents.folder``):

- ``config.json``: what the agent is (algorithm; its kind and the kind's settings, ``agent``,
  ``correction`` and ``plan`` as ``agents.kinds.AgentSpec`` writes them; env arguments;
  hyperparameters including the policy class name and ``policy_kwargs``).
- ``policy.pth``: the SB3 policy's ``state_dict``, read with ``torch.load(weights_only=True)``
  (tensors only) into a policy built afresh from ``config.json`` and the observation and action
  spaces the agent acts in.
- ``normalization.json``: the observation and return normalization statistics (SB3's
  ``VecNormalize``: ``obs_rms`` mean, var and count, ``clip_obs``, ``epsilon``, ``norm_obs``, ...).
- ``model.zip`` (optional): SB3's own format, for ``PPO.load`` / ``SAC.load``. This module never
  opens it: SB3 unpickles parts of it, and unpickling can run arbitrary code.

``load_agent`` returns a policy with SB3's ``predict`` and, for the kinds with the paper
controller in the loop, the env wrapper the policy acts through
(``ddct_gym.rollout.rollout(policy, scenarios, acting_env_kwargs(config), wrap=wrap)``).

Legacy folders (``model.zip`` plus ``vecnormalize.pkl`` only, or an rl-zoo3 run folder) load
only with ``trust_pickles=True``, with a warning. Convert a trusted one once into the format
above with

    python -m agents.loading convert FOLDER [--delete-pickles]

A checkpoint of a run (``RUN/checkpoints/<algo>_<n>_steps.pth`` and its normalization file)
becomes an agent folder of its own, which ``evaluate.py --policy`` takes, with

    python -m agents.loading checkpoint RUN STEPS OUT
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.folder import CONFIG_FILE, NORMALIZATION_FILE, POLICY_FILE, SB3_MODEL_FILE, read_config
from agents.gated import GATED, load_gated
from agents.sb3_loading import convert, export_checkpoint, load_sb3_agent


def load_agent(folder: str | Path, trust_pickles: bool = False
               ) -> tuple[Any, Callable[[Any], Any] | None, dict[str, Any]]:
    """(policy, env wrapper or None, config) of an agent folder: a gated agent (``agents.gated``)
    or an SB3 agent (``agents.sb3_loading.load_sb3_agent``).

    Reads ``config.json``, ``policy.pth`` and ``normalization.json``; no code from the folder
    runs. A legacy folder (``model.zip`` and ``vecnormalize.pkl`` only, or an rl-zoo3 run folder)
    loads only with ``trust_pickles=True``, with a warning; otherwise ``AgentFormatError`` says how to
    convert it."""
    folder = Path(folder)
    config_path = folder / CONFIG_FILE
    if config_path.is_file():
        config = read_config(config_path)
        if config.get("agent") == GATED:
            return load_gated(folder, config, trust_pickles)
    return load_sb3_agent(folder, trust_pickles)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.loading", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    conv = commands.add_parser("convert", help="rewrite a trusted legacy agent folder into the pickle-free format")
    conv.add_argument("folder", type=Path)
    conv.add_argument("--delete-pickles", action="store_true",
                      help="delete model.zip and vecnormalize.pkl once the converted agent is checked")
    ckpt = commands.add_parser("checkpoint", help="write a run's checkpoint as an agent folder of its own")
    ckpt.add_argument("run", type=Path, help="the train.py run folder")
    ckpt.add_argument("steps", type=int, help="the checkpoint's env steps, as in its file names")
    ckpt.add_argument("out", type=Path, help="the agent folder to write (new or empty)")
    args = parser.parse_args(argv)
    try:
        if args.command == "checkpoint":
            export_checkpoint(args.run, args.steps, args.out)
        else:
            convert(args.folder, args.delete_pickles)
    except (ValueError, OSError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    if args.command == "checkpoint":
        print(f"wrote {args.out}: the checkpoint of {args.run} at {args.steps} steps")
    else:
        kept = "; deleted the pickles" if args.delete_pickles else f"; {SB3_MODEL_FILE} stays in place, never read"
        print(f"converted {args.folder}: {POLICY_FILE}, {NORMALIZATION_FILE} and {CONFIG_FILE}{kept}")


if __name__ == "__main__":
    main()
