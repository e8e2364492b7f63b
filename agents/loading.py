"""Load a trained agent folder (its files: ``agents.folder``) as a policy, without running any
code that the folder holds: a gated agent (``agents.gated``) or an SB3 agent
(``agents.sb3_loading``). ``load_agent`` returns a policy with SB3's ``predict`` and the env
wrapper it acts through, if any
(``ddct_gym.rollout.rollout(policy, scenarios, acting_env_kwargs(config), wrap=wrap)``).

A trusted rl-zoo3 run folder (pickles only) becomes an agent folder with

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

from agents.folder import CONFIG_FILE, NORMALIZATION_FILE, POLICY_FILE, read_config
from agents.gated import GATED, load_gated
from agents.sb3_loading import convert, export_checkpoint, load_sb3_agent


def load_agent(folder: str | Path, trust_pickles: bool = False
               ) -> tuple[Any, Callable[[Any], Any] | None, dict[str, Any]]:
    """(policy, env wrapper or None, config) of an agent folder; an rl-zoo3 run folder only with
    ``trust_pickles=True`` (``agents.sb3_loading.load_sb3_agent``)."""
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
    conv = commands.add_parser("convert", help="rewrite a trusted rl-zoo3 run folder into the pickle-free format")
    conv.add_argument("folder", type=Path)
    conv.add_argument("--delete-pickles", action="store_true",
                      help="delete the pickles once the converted agent is checked")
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
        kept = "; deleted the pickles" if args.delete_pickles else "; the pickles stay in place, never read"
        print(f"converted {args.folder}: {POLICY_FILE}, {NORMALIZATION_FILE} and {CONFIG_FILE}{kept}")


if __name__ == "__main__":
    main()
