"""Sweep train.py over seeds and hyperparameters with Ray Tune; keep a table and the best agent.

    python sweep.py --out runs/sweep --space seed=1,2,3,4,5 --train "--preset scratch --total-timesteps 3000000"
    python sweep.py --out runs/lr --space seed=1,2 --space hp.learning_rate=1e-4,3e-4 --metric validation/success_rate
    RAY_ADDRESS=auto python sweep.py ...     # on an existing Ray cluster (or through ray job submit)

Each trial is one ``train.main([...])`` run with the flags of ``--train`` and the trial's values
(``NAME=a,b,c`` grids; ``hp.KEY=...`` for a key of the hyperparameter preset; samplers
``uniform(lo,hi)``, ``loguniform(lo,hi)``, ``randint(lo,hi)``, ``choice(a,b)`` drawn
``--num-samples`` times; see ``agents/integrations/ray_tune.py``), asking Tune for ``--cpus-per-trial`` CPUs
(default 1). At the end it writes ``<out>/trials.csv`` and ``<out>/trials.md`` (every trial, best
first by ``--metric``) and copies the best trial's agent folder to ``<out>/best/``:

    python evaluate.py --policy runs/sweep/best --suite standard,robust --front

Ray: without ``RAY_ADDRESS`` a local Ray instance is started with ``--num-cpus`` CPUs (0: all);
with it, the sweep joins that cluster (``--num-cpus`` is then ignored).
"""

from __future__ import annotations

import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from agents.flags import parse


@dataclass
class Args:
    out: str = "runs/sweep"
    """the sweep's folder: trials.csv, trials.md, best/ and (by default) Tune's files under tune/"""
    train: str = ""
    """train.py's flags for every trial, one string (e.g. "--preset scratch --total-timesteps 3000000")"""
    space: list[str] = field(default_factory=list)
    """NAME=a,b,c or NAME=sampler(...), repeatable; NAME a train.py flag or hp.KEY"""
    metric: str = "validation/below_front"
    """the metric that picks the best trial (any validation/* column of train.py)"""
    mode: str = "max"
    """max or min"""
    num_samples: int = 1
    """repetitions of the grid (each draws the samplers anew)"""
    cpus_per_trial: int = 1
    """CPUs each trial asks for (and train.py's --torch-threads)"""
    max_concurrent: int = 0
    """trials at once at most (0: as many as the CPUs allow)"""
    num_cpus: int = 0
    """CPUs of the local Ray instance (0: all of the machine's); ignored with RAY_ADDRESS"""
    storage: str = ""
    """where Tune keeps trials and their agents (default: <out>); on a multi-node cluster a folder every node
    reaches, or s3://..."""
    name: str = "tune"
    """Tune's experiment name (a folder under the storage)"""


# Counts that must be at least this: flag -> lowest value.
_AT_LEAST = {"num_samples": 1, "cpus_per_trial": 1, "max_concurrent": 0, "num_cpus": 0}


def parse_args(argv: list[str] | None = None) -> Args:
    args, parser = parse(Args, argv, "sweep.py", __doc__, appended=("space",))
    if args.mode not in ("max", "min"):
        parser.error(f"--mode must be max or min, got {args.mode!r}")
    if not args.space:
        parser.error("give the search space with --space NAME=VALUES (e.g. --space seed=1,2,3,4,5)")
    for name, lowest in _AT_LEAST.items():
        if getattr(args, name) < lowest:
            parser.error(f"--{name.replace('_', '-')} must be >= {lowest}, got {getattr(args, name)}")
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        parser.error(f"--out {out} is not a new or empty folder (an earlier sweep's?): choose another --out")
    return args


def main(argv: list[str] | None = None) -> None:
    import ray

    from agents.integrations import ray_tune

    args = parse_args(argv)
    command = " ".join(["python sweep.py", *(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))])
    try:
        space = ray_tune.parse_space(args.space)
        train_flags = shlex.split(args.train)
        ray_tune.check_sweep(train_flags, space, args.metric, args.cpus_per_trial)  # before Ray starts
    except ValueError as e:
        print(f"sweep.py: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None

    # 1. Ray: a local instance, or the cluster of RAY_ADDRESS.
    if not ray.is_initialized():
        local = not os.environ.get("RAY_ADDRESS")
        ray.init(num_cpus=(args.num_cpus or None) if local else None, include_dashboard=False)
    print(f"Ray: {ray.cluster_resources().get('CPU', 0):g} CPUs; each trial asks for {args.cpus_per_trial}")

    # 2. The trials.
    t0 = time.perf_counter()
    results = ray_tune.run_sweep(args.out, train_flags, space, args.metric, args.mode, args.num_samples,
                                 args.cpus_per_trial, args.max_concurrent, args.storage, args.name)
    errors = [r for r in results if r.error]

    # 3. The table and the best agent.
    csv_path, md_path = ray_tune.write_table(results, args.out, space, args.metric, args.mode, command)
    print(f"{len(results)} trials in {time.perf_counter() - t0:.0f} s ({len(errors)} failed); wrote {csv_path}, "
          f"{md_path}")
    print(md_path.read_text())
    if len(errors) == len(results):
        sys.exit(f"sweep.py: error: every trial failed (first: {errors[0].error})")
    best = ray_tune.copy_best(results, Path(args.out) / "best", args.metric, args.mode)
    print(f"best by {args.metric} ({args.mode}): {best}; evaluate with: python evaluate.py --policy {best}")


if __name__ == "__main__":
    main()
