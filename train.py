"""Train a PPO or SAC shift policy on DDCTShift-v0: ``python train.py --help``.

    python train.py                                   # the default run: PPO from scratch, ppo_scratch.yml
    python train.py --algo sac --agent residual --out runs/sac_residual
    python train.py --resume runs/agent --total-timesteps 4000000
    python train.py --recipe agents/recipes/ppo_realistic.yml --out runs/ppo_realistic

The flags and the preset become one ``agents.config.RunConfig``; ``agents.training.train``
runs it into its folder (``agents.folder.RunFolder``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from agents import recipe
from agents.config import RunConfig, parse_args
from agents.flags import Parser
from agents.training import RunError, RunInterruptedError, train


def _fail(message: str) -> None:
    print(f"train.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def run_recipe(argv: list[str]) -> None:
    """``--recipe FILE --out OUT``: the recipe's stages in order, then its agent (``agents.recipe``)."""
    parser = Parser(prog="train.py", description=recipe.__doc__)
    parser.add_argument("--recipe", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    ns = parser.parse_args(argv)
    try:
        agent = recipe.run(ns.recipe, ns.out, main)
    except ValueError as e:
        _fail(str(e))
    print(f"train.py: the recipe {ns.recipe} wrote the agent {agent}")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if any(a == "--recipe" or a.startswith("--recipe=") for a in argv):
        run_recipe(argv)
        return
    args = parse_args(argv)
    try:
        cfg = RunConfig.build(args, command=" ".join(["python", "train.py", *argv]))
        train(cfg)
    except (RunError, ValueError) as e:
        _fail(str(e))
    except RunInterruptedError as e:
        print(f"train.py: {e}", file=sys.stderr)
        raise SystemExit(e.exit_status) from None


if __name__ == "__main__":
    main()
