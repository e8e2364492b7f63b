"""Train a PPO, SAC or TQC shift policy on DDCTShift-v0 (native vector env; ``--workers K`` shards it).

    python train.py --algo ppo --total-timesteps 2000000 --out runs/ppo
    python train.py --agent plan --total-timesteps 300000 --out runs/plan
    python train.py --algo sac --agent residual --out runs/sac_residual
    python train.py --resume runs/ppo --total-timesteps 4000000
    python train.py --recipe agents/recipes/ppo_realistic.yml --out runs/ppo_realistic

``--agent`` is the agent kind (``agents/kinds.py``): ``scratch`` (the default), ``plain``,
``residual``, ``plan`` or ``plan+residual``. Each kind has its preset,
``agents/hyperparams/<algo>_<kind>.yml`` (``plain``: ``<algo>.yml``; ``plan+residual``:
``<algo>_plan_residual.yml``): SB3's hyperparameters, the env arguments with the reward
weights, and the kind's settings (``correction``: the correction's bounds; ``plan``: the tempo
range and release time). Flags override them. What the agent is rewarded for is the env's
``RewardWeights`` alone (``env_kwargs.reward_weights``, ``comfort_reward_weights``, ``--reward``).

Writes into ``--out`` (refused when it is not empty, unless ``--overwrite`` clears it first):
``config.json`` (``agents.config.RunConfig``: algorithm, agent kind and its settings, env kwargs,
hyperparameters, seed, every flag; written at the start with ``"finished": false``, completed at
the end with timing and validation), the agent in the pickle-free format of ``agents.folder``
(``policy.pth``, ``normalization.json``, and ``training_state.pth`` for ``--resume``), SB3's own
``model.zip`` (for users of ``PPO.load``; this project never reads it), ``progress.csv`` and TensorBoard logs,
``checkpoints/`` (``<algo>_<n>_steps.pth``, ``.state.pth``, ``<algo>_vecnormalize_<n>_steps.json``
and SB3's ``<algo>_<n>_steps.zip``), and ``learning_curve.png`` (validation metrics over
training). The folder is an agent that ``evaluate.py --policy FOLDER`` evaluates.

On Ctrl-C (SIGINT), SIGTERM or an error inside training, the model and its statistics so far
are saved, ``config.json`` marks the run unfinished, and train.py exits with one line.
``--resume RUN_DIR`` continues a run from its latest checkpoint or saved model with every flag
of its ``config.json`` (a flag given that contradicts them is refused; ``--total-timesteps``,
``--torch-threads``, ``--workers`` and ``--[no-]progress-bar`` may change), appending to its ``progress.csv``
(rows logged after the save it continues from move to ``progress.trimmed.csv``).

``--recipe FILE --out OUT`` runs a training recipe (``agents/recipe.py``): several runs in
order, each from an earlier one's agent, and the agent they make, in ``OUT/agent``.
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
    args = parse_args(argv, __doc__)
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
