"""The README's training script, run as written, scored on suites it never saw.

The script is plain stable-baselines3 PPO on ``gym.make_vec("DDCTShift-v0", 64)`` (the registered
task, no env arguments, no curriculum) with the hyperparameters of ``agents/hyperparams/ppo.yml``.
This runs its code block from README.md with the seed and the step count given, then scores the
policy on ``robust``, ``realistic`` and a 400-shift held-out draw of each distribution (the ones
``python -m ddct_gym.suites --holdout FILE [--distribution realistic]`` writes), and prints one
table row per seed:

    python benchmarks/plain_sb3.py [--seeds 0 1] [--steps 1000000] [--torch-threads 1]
    python benchmarks/plain_sb3.py --env-kwargs '{"randomize": false}'   # another task, for comparison

``--env-kwargs`` passes env arguments (JSON) to the script's ``gym.make_vec``, to compare the
registered task with others.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # train.py sits at the top of the checkout
from ddct_gym import suites  # noqa: E402
from ddct_gym.rollout import rollout  # noqa: E402

LEARN = re.compile(r"model\.learn\((\d[\d_]*)\)")


def readme_script() -> str:
    """The README's block that trains the model (the one with ``model.learn``)."""
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    return next(b for b in blocks if LEARN.search(b))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--steps", type=int, default=None, help="env steps (default: the README's)")
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument("--env-kwargs", type=json.loads, default={},
                        help="JSON env arguments for the script's gym.make_vec (default: none, the registered task)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.torch_threads)
    script = readme_script()
    steps = args.steps or int(LEARN.search(script).group(1).replace("_", ""))
    test = {"robust": suites.load("robust"), "held-out robust (400)": suites.holdout("robust"),
            "realistic": suites.load("realistic"), "held-out realistic (400)": suites.holdout("realistic")}
    print(f"| seed | steps | training s | {' | '.join(f'{name}: success, within 10 m/s^3' for name in test)} |")
    print("|---|---|---|" + "---|" * len(test))
    for seed in args.seeds:
        code = LEARN.sub(f"model.learn({steps})", script).replace("seed=0", f"seed={seed}")
        if args.env_kwargs:
            code = code.replace('gym.make_vec("DDCTShift-v0", 64)', 'gym.make_vec("DDCTShift-v0", 64, **ENV_KWARGS)')
        namespace: dict = {"ENV_KWARGS": args.env_kwargs}
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            exec(compile(code, "README.md", "exec"), namespace)
        seconds = time.perf_counter() - start
        cells = []
        for scenarios in test.values():
            mode = args.env_kwargs.get("action_mode", "shift")
            m = rollout(namespace["model"], scenarios, {"action_mode": mode}).metrics
            within = m["success"] & (m["peak_jerk"] <= 10.0)
            cells.append(f"{100 * np.mean(m['success']):.1f} %, {100 * np.mean(within):.1f} %")
        print(f"| {seed} | {steps:,} | {seconds:.0f} | {' | '.join(cells)} |", flush=True)


if __name__ == "__main__":
    main()
