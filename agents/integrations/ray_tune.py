"""Ray Tune sweeps of training runs: one trial = one ``agents.training.train`` run of train.py's
flags (parsed by ``agents.config``), its final validation
metrics reported to Tune, its agent folder kept as the trial's Tune checkpoint.

    from agents.integrations import ray_tune
    space = ray_tune.parse_space(["seed=1,2,3,4,5", "hp.learning_rate=1e-4,3e-4"])
    results = ray_tune.run_sweep("runs/sweep", ["--preset", "scratch"], space, metric="validation/below_front")
    ray_tune.write_table(results, "runs/sweep", space, "validation/below_front")
    ray_tune.copy_best(results, "runs/sweep/best", "validation/below_front")

(``sweep.py`` is the command line of the same steps.)

A search space is a list of ``NAME=SPEC``. ``NAME`` is a flag of train.py (``seed``, ``n_envs``,
``total_timesteps``, ``reward``, ``agent``, ...; dashes or underscores), or ``hp.KEY``: a key of
the hyperparameter preset's ``DDCTShift-v0`` section (``hp.learning_rate``, ``hp.n_steps``,
``hp.ent_coef``, ...), which the trial writes into a copy of the preset (its ``--hyperparams``).
``SPEC`` is either values ``a,b,c`` (a grid: every combination of all grids is a trial) or one of
``uniform(lo,hi)``, ``loguniform(lo,hi)``, ``randint(lo,hi)``, ``choice(a,b,...)`` (drawn anew for
each of ``num_samples`` repetitions of the grid). Values are read as int, float, true/false, or
text.

Resources: a trial asks Tune for ``cpus_per_trial`` CPUs (default 1) and runs train.py with
``--torch-threads`` equal to them: train.py steps its native vector env in its own process, so
one CPU is what a trial uses. Tune runs as many trials at once as the cluster's CPUs allow
(``max_concurrent`` caps it).

Files: Tune's own under ``<storage>/<name>/`` (``storage`` defaults to ``<out>``; on a cluster
of several machines it must be storage all of them reach: a shared folder, or ``s3://...``);
each trial's train.py run in ``<trial dir>/agent/`` (Tune's local folder of the trial), reported
as the trial's checkpoint, which Tune copies into the storage
(``<storage>/<name>/<trial>/checkpoint_000000/``; the local folder is then removed);
``copy_best`` fetches the best one from there.
"""

from __future__ import annotations

import csv
import dataclasses
import inspect
import itertools
import math
import re
import shutil
from pathlib import Path
from typing import Any

import yaml

from agents.config import Args, RunConfig, hyperparams_path, parse_args
from agents.flags import to_argv
from agents.training import train

METRICS = ("validation/success_rate", "validation/comfort_share", "validation/below_front",
           "validation/peak_jerk_mean", "validation/friction_work_mean")
# Flags a trial sets itself (or that make no sense in a sweep).
OWN_FLAGS = ("out", "overwrite", "resume", "progress_bar", "torch_threads", "hyperparams")
_SAMPLERS = ("uniform", "loguniform", "randint", "choice")


def _value(text: str) -> Any:
    text = text.strip()
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_space(items: list[str]) -> dict[str, dict[str, Any]]:
    """``["seed=1,2", "hp.learning_rate=loguniform(1e-5,1e-3)"]`` -> Tune's search space:
    ``{"train": {"seed": grid_search([1, 2])}, "hp": {"learning_rate": loguniform(1e-5, 1e-3)}}``.
    A ``ValueError`` names what is wrong."""
    from ray import tune

    flags = [f.name for f in dataclasses.fields(Args) if f.name not in OWN_FLAGS]
    space: dict[str, dict[str, Any]] = {"train": {}, "hp": {}}
    for item in items:
        name, sep, spec = item.partition("=")
        name = name.strip()
        if not sep or not name or not spec.strip():
            raise ValueError(f"search space entry {item!r}: expected NAME=VALUES or NAME=SAMPLER(...)")
        if name.startswith("hp."):
            section, key = "hp", name[3:]
            if not key:
                raise ValueError(f"search space entry {item!r}: hp. needs a hyperparameter name")
        else:
            section, key = "train", name.lstrip("-").replace("-", "_")
            if key not in flags:
                raise ValueError(f"search space entry {item!r}: {name!r} is not a train.py flag a sweep can set "
                                 f"(flags: {', '.join(sorted(flags))}; hyperparameters as hp.NAME)")
        if key in space[section]:
            raise ValueError(f"search space entry {item!r}: {name} is given twice")
        match = re.fullmatch(r"\s*(\w+)\((.*)\)\s*", spec)
        if match and match.group(1) in _SAMPLERS:
            kind, args = match.group(1), [_value(v) for v in match.group(2).split(",")]
            if kind == "choice":
                space[section][key] = tune.choice(args)
                continue
            if len(args) != 2 or not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args):
                raise ValueError(f"search space entry {item!r}: {kind}(lo,hi) takes two numbers")
            if kind == "loguniform" and not 0 < args[0] < args[1]:
                raise ValueError(f"search space entry {item!r}: loguniform needs 0 < lo < hi")
            space[section][key] = getattr(tune, kind)(*args)
        else:
            space[section][key] = tune.grid_search([_value(v) for v in spec.split(",")])
    return space


# Base flags a trial sets itself: given in --train they would be overridden silently.
TRIAL_FLAGS = ("--out", "--overwrite", "--resume", "--progress-bar", "--no-progress-bar", "--torch-threads")
TIMING_METRICS = ("timing/steps", "timing/wall_s", "timing/steps_per_s")
MAX_DRY_RUNS = 1000  # combinations of searched values parsed before the sweep; beyond, each value alone


def known_metrics() -> tuple[str, ...]:
    """What a trial reports: train.py's validation figures (``ddct_gym.rollout.summarize``'s and
    ``below_front``) and its timing."""
    from collections import defaultdict
    from types import SimpleNamespace

    import numpy as np

    from ddct_gym.rollout import summarize

    figures = summarize(SimpleNamespace(metrics=defaultdict(lambda: np.zeros(1))))
    return (*(f"validation/{k}" for k in (*figures, "below_front")), *TIMING_METRICS)


def check_sweep(train_flags: list[str], space: dict[str, dict[str, Any]], metric: str, cpus_per_trial: int = 1
                ) -> None:
    """Everything a sweep can get wrong before its first trial trains (``ValueError``): base
    flags a trial sets itself, a metric no trial reports, and every combination of the searched
    train.py values (samplers at their ends) dry-run through train.py's parser."""
    given = [f for f in train_flags if f.partition("=")[0] in TRIAL_FLAGS]
    if given:
        raise ValueError(f"--train: {', '.join(given)} is set by each trial itself; drop it")
    known = known_metrics()
    if metric not in known:
        raise ValueError(f"--metric {metric!r} is not a figure a trial reports; choose one of {', '.join(known)}")
    keys = list(space["train"])
    values = [candidate_values(space["train"][k]) for k in keys]
    if math.prod(len(v) for v in values) <= MAX_DRY_RUNS:
        combos = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values)]
    else:
        combos = [{k: v} for k, vs in zip(keys, values, strict=True) for v in vs]
    for combo in combos or [{}]:
        parse_trial_flags(trial_argv(train_flags, combo), cpus_per_trial, combo)
    check_hyperparams(train_flags, space)


def candidate_values(domain: Any) -> list[Any]:
    """The values of a search-space entry a trial may get: a grid's or a choice's values, a
    sampler's ends."""
    from ray.tune.search.sample import Categorical, Float, Integer

    if isinstance(domain, dict) and "grid_search" in domain:
        return list(domain["grid_search"])
    if isinstance(domain, Categorical):
        return list(domain.categories)
    if isinstance(domain, Integer):  # randint's upper end is exclusive
        return [domain.lower, domain.upper - 1]
    if isinstance(domain, Float):
        return [domain.lower, domain.upper]
    return []


def parse_trial_flags(argv: list[str], cpus_per_trial: int = 1, values: dict[str, Any] | None = None) -> Any:
    """train.py's ``Args`` of a trial's flags, parsed as the trial will (with an --out of its own),
    or a ``ValueError`` carrying train.py's one-line error."""
    import contextlib
    import io
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        flags = [*argv, "--out", str(Path(scratch) / "agent"), "--no-progress-bar", "--torch-threads",
                 str(max(cpus_per_trial, 1))]
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                return parse_args(flags)
        except SystemExit:
            why = err.getvalue().strip().removeprefix("train.py: error: ")
            trial = f"the trial values {values}" if values else "the flags"
            raise ValueError(f"train.py refuses {trial} with --train {' '.join(argv)!r}: {why}") from None


def check_hyperparams(train_flags: list[str], space: dict[str, dict[str, Any]]) -> None:
    """Fails early (``ValueError``) when the base flags do not parse or an ``hp.`` key is neither
    in the preset nor an argument of the algorithm's SB3 class."""
    args = parse_trial_flags(train_flags)
    preset = yaml.safe_load(hyperparams_path(args).read_text())["DDCTShift-v0"]
    from agents.sb3_loading import algo_class

    known = set(preset) | set(inspect.signature(algo_class(args.algo).__init__).parameters) - {"self", "env"}
    unknown = sorted(set(space["hp"]) - known)
    if unknown:
        raise ValueError(f"hyperparameters {', '.join(unknown)} are neither in {hyperparams_path(args)} nor "
                         f"arguments of SB3's {args.algo.upper()}")


def trial_argv(train_flags: list[str], params: dict[str, Any]) -> list[str]:
    """train.py's flags for one trial: the sweep's fixed flags, then the trial's values."""
    return [*train_flags, *to_argv(params)]


def train_trial(config: dict[str, Any]) -> None:
    """Tune's trainable: one train.py run in ``<trial dir>/agent``, then one report with its final
    validation metrics (``validation/*``), its timing (``timing/*``), and the agent folder as the
    trial's checkpoint."""
    from ray import tune

    trial_dir = Path(tune.get_context().get_trial_dir())
    trial_dir.mkdir(parents=True, exist_ok=True)
    out = trial_dir / "agent"
    argv = trial_argv(config["flags"], config.get("train", {}))
    threads = str(max(int(config.get("cpus_per_trial", 1)), 1))
    if config.get("hp"):
        args = parse_args(argv)
        doc = yaml.safe_load(hyperparams_path(args).read_text())
        doc["DDCTShift-v0"].update(config["hp"])
        hp_file = trial_dir / "hyperparams.yml"
        hp_file.write_text(yaml.safe_dump(doc, sort_keys=False))
        argv += ["--hyperparams", str(hp_file)]
    argv += ["--out", str(out), "--overwrite", "--no-progress-bar", "--torch-threads", threads]
    try:
        run = train(RunConfig.build(parse_args(argv), command=" ".join(["python", "train.py", *argv])))
    except SystemExit as e:  # parse_args' one-line error
        raise RuntimeError(f"train.py {' '.join(argv)} exited with status {e.code}") from None
    metrics: dict[str, Any] = {f"validation/{k}": v for k, v in (run.get("validation") or {}).items()}
    metrics.update({f"timing/{k}": run["timing"][k] for k in ("steps", "wall_s", "steps_per_s")})
    tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(out)))
    shutil.rmtree(out, ignore_errors=True)  # Tune holds its copy now, in the storage


def run_sweep(out: str | Path, train_flags: list[str], space: dict[str, dict[str, Any]], metric: str,
              mode: str = "max", num_samples: int = 1, cpus_per_trial: int = 1, max_concurrent: int = 0,
              storage: str = "", name: str = "tune") -> Any:
    """Runs the sweep with Ray Tune (connecting to ``ray.init()``'s cluster, which the caller
    starts or joins); returns Tune's ``ResultGrid``."""
    from ray import tune

    train_flags = _absolute_paths(train_flags)
    check_hyperparams(train_flags, space)
    storage_path = storage or str(Path(out).resolve())
    trainable = tune.with_resources(train_trial, {"cpu": cpus_per_trial})
    tuner = tune.Tuner(
        trainable,
        param_space={"flags": train_flags, "cpus_per_trial": cpus_per_trial, **space},
        tune_config=tune.TuneConfig(metric=metric, mode=mode, num_samples=num_samples,
                                    max_concurrent_trials=max_concurrent or None),
        run_config=tune.RunConfig(name=name, storage_path=storage_path, verbose=1,
                                  failure_config=tune.FailureConfig(max_failures=0)),
    )
    return tuner.fit()


def _absolute_paths(flags: list[str]) -> list[str]:
    """Paths given to train.py made absolute: trials run in their own working directories."""
    flags = list(flags)
    for i, flag in enumerate(flags):
        if flag == "--hyperparams" and i + 1 < len(flags):
            flags[i + 1] = str(Path(flags[i + 1]).resolve())
        elif flag.startswith("--hyperparams="):
            flags[i] = "--hyperparams=" + str(Path(flag.partition("=")[2]).resolve())
    return flags


def trial_rows(results: Any, space: dict[str, dict[str, Any]], metric: str, mode: str = "max"
               ) -> list[dict[str, Any]]:
    """One row per trial, best first by ``metric`` (trials without it last)."""
    rows = []
    for result in results:
        config, metrics = result.config or {}, result.metrics or {}
        row: dict[str, Any] = {"trial": metrics.get("trial_id", Path(result.path).name),
                               "status": "error" if result.error else "ok"}
        for section in ("train", "hp"):
            for key in space.get(section, {}):
                row[key if section == "train" else f"hp.{key}"] = config.get(section, {}).get(key)
        for m in (*METRICS, "timing/steps", "timing/steps_per_s", "timing/wall_s"):
            row[m] = metrics.get(m)
        if metric not in row:
            row[metric] = metrics.get(metric)
        row["path"] = result.path
        rows.append(row)

    def key(row: dict[str, Any]) -> tuple[int, float]:
        v = row.get(metric)
        ok = isinstance(v, (int, float)) and math.isfinite(v)
        return (0, -v if mode == "max" else v) if ok else (1, 0.0)

    return sorted(rows, key=key)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def write_table(results: Any, out: str | Path, space: dict[str, dict[str, Any]], metric: str, mode: str = "max",
                command: str = "") -> tuple[Path, Path]:
    """``<out>/trials.csv`` and ``<out>/trials.md``: every trial, best first by ``metric``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = trial_rows(results, space, metric, mode)
    columns = list(dict.fromkeys(k for r in rows for k in r)) or ["trial"]
    csv_path, md_path = out / "trials.csv", out / "trials.md"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    shown = [c for c in columns if c != "path"]
    lines = ["# Sweep", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [f"{len(rows)} trials, best first by `{metric}` ({mode}); the best trial's agent is `best/`.", "",
              "| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    lines += ["| " + " | ".join(_cell(r.get(c)) for c in shown) + " |" for r in rows]
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path


def copy_best(results: Any, dest: str | Path, metric: str, mode: str = "max") -> Path:
    """Copies the best trial's agent folder (its Tune checkpoint) to ``dest`` (new or empty; an
    existing agent there is never replaced); ``dest`` is then an agent folder for
    ``evaluate.py --policy``."""
    dest = Path(dest)
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise ValueError(f"{dest} exists and is not an empty folder: move it away, or copy the best trial elsewhere")
    best = results.get_best_result(metric=metric, mode=mode, scope="last")
    if best.checkpoint is None:
        raise ValueError(f"no trial reported {metric} with an agent")
    best.checkpoint.to_directory(str(dest))
    return dest
