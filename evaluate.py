"""Evaluate shift policies on fixed scenario suites: one table, one set of figures, every policy alike.

    python evaluate.py --policy paper --policy ramp --suite standard --out out/eval
    python evaluate.py --policy paper:time_scale=0.7 --policy runs/ppo --suite robust --front
    python evaluate.py --policy paper --suite my_suite.json
    python evaluate.py --policy launch --suite launch,launch_abuse --front

Policies: ``paper`` (the paper's controller, default knob), ``paper:time_scale=X``, ``ramp``
(open-loop clutch-to-clutch ramp), or an agent folder written by ``train.py`` (``config.json``,
``policy.pth``, ``normalization.json``; see ``agents/loading.py``). An rl-zoo3 run folder
(pickles only) needs ``--trust-pickles``, or better a one-time ``python -m agents.loading convert
FOLDER``. A folder's label in the tables
is its name, or as many of its last path parts as tell it apart from the other policies.
Suites: ``paper``, ``standard``, ``robust``, ``robust_wide``, ``realistic``
(``ddct_gym/suites/*.json``) or a JSON file of scenarios (reset options plus ``seed``); several
with commas. Each policy runs each suite as one batch on the native vector env.

Launch suites (``launch``, ``launch_abuse``, or a file of launch scenarios: no ``shift``) run on
DDCTLaunch-v0 with the launch policies ``launch`` (``baselines.LaunchController``),
``launch:time_scale=X`` and agent folders trained on DDCTLaunch-v0; ``--front`` sweeps
``LAUNCH_TIME_SCALES`` (``--front-scales`` does not apply). Shift and launch suites are not mixed
in one run. ``ddct_gym.launch_report`` writes their ``metrics.csv``, ``report.md``, traces and
``front_<suite>.png``.

Writes into ``--out``: ``report.md`` (a table per suite), ``metrics.csv`` (one row per policy
and suite), ``groups.csv`` (one row per policy, suite and kind of shift: power-off, power-on
upshift, power-on downshift, and each power-on kind by pedal band, < 0.4, 0.4-0.7, > 0.7; each
beside the controller's comfort at time_scale 1.0 on the same shifts, and whether the controller
keeps more of them within the comfort bound), ``fig7_upshift_1-2.png`` /
``fig8_downshift_2-1.png`` (the paper's two shifts, all policies overlaid), ``bars_<suite>.png``
(peak jerk and friction work per shift type), ``front_<suite>.png`` (with ``--front``: the paper
controller's time_scale sweep as its jerk-versus-friction-work front, every other policy as a
point), ``comfort_front_<suite>.png`` (with ``--front``: the same sweep as a front of the share
within the comfort bound against friction work), ``per_shift_<suite>.png`` (with ``--front``:
the spread of the per-shift savings), ``comfort_<suite>.png`` (with ``--front``: per policy and
sweep setting, the shifts that complete within the comfort bound, those that complete above it,
and those that fail), and ``traces/<policy>__<suite>.npz`` (every per-step trace, for users' own
plots). An existing, non-empty ``--out`` is refused unless ``--overwrite`` (which clears it
first).

Whole drive cycles (``--cycle wltc_3b,ftp75``, ``ddct_gym.cycles.CYCLES``, or a segment
``wltc_3b[0:120]`` from 0 to 120 s) run on DDCTDrive-v0,
``--cars`` randomized cars each (default 5): a policy is a shift policy with a launch policy,
``SHIFT[+LAUNCH]`` (``paper``, ``paper:time_scale=X`` or an agent folder acting in the shift
frame; ``launch`` by default, ``launch:time_scale=X`` or a DDCTLaunch-v0 agent folder), so that
``--policy paper`` is the paper's controller in the shift windows and the launch controller in
the launch windows. ``ddct_gym.cycle_report`` writes ``cycle.csv``, ``report.md`` and a figure
per cycle; ``--suite`` does not apply.

User errors (an unknown policy or suite, a malformed suite file, an agent folder that cannot be
loaded, ...) end with one line ``evaluate.py: error: ...`` and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.flags import Parser
from agents.policies import launch_agent, launch_policy, make_policy
from baselines import FRONT_TIME_SCALES, front
from ddct_gym import suites
from ddct_gym.metrics import COMFORT_JERK, comfort_front_work, front_work
from ddct_gym.rendering import shift_figure
from ddct_gym.rollout import POWER_OFF_PEDAL, TRACE_KEYS, RolloutResult, rollout, summarize, summarize_groups

COLUMNS = ("policy", "suite", "n", "success_rate", "peak_jerk_mean", "peak_jerk_max", "rms_jerk_mean",
           "comfort_share", "friction_work_mean", "friction_work_norm_mean", "shift_duration_mean",
           "torque_hole_mean", "vdv_mean", "below_front", "per_shift_saving_mean", "per_shift_saving_median",
           "at_or_below_own_front", "controller_best_comfort", "comfort_front_work", "below_comfort_front")
GROUP_COLUMNS = ("policy", "suite", "group", "n", "success_rate", "peak_jerk_mean", "peak_jerk_max", "comfort_share",
                 "friction_work_mean", "shift_duration_mean", "controller_comfort_share", "controller_more_comfortable")
CONTROLLER = "paper"  # the controller at time_scale 1.0: every group of every policy is compared with it


@dataclass
class Args:
    policy: list[str] = field(default_factory=lambda: ["paper", "ramp"])
    suite: str = "standard"
    out: str = "out/eval"
    front: bool = False
    front_scales: str = ",".join(str(s) for s in FRONT_TIME_SCALES)
    overwrite: bool = False
    shield: bool = False  # run every shift policy with the safety shield on; adds shield_share
    trust_pickles: bool = False
    cycle: str | None = None  # drive cycles, comma-separated: DDCTDrive-v0 instead of the suites
    cars: int = 5
    workers: int = 1  # processes that step each suite's batch (ddct_gym.sharded); the same results
    labels: dict[str, str] = field(default_factory=dict)
    """each policy spec's label in the tables and file names (``policy_labels``)"""
    sweep: list[str] = field(default_factory=list)
    """with ``--front``: the controller's ``--front-scales`` settings as policy specs"""


def _parser() -> argparse.ArgumentParser:
    parser = Parser(prog="evaluate.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", action="append", help="policy spec (repeatable); default: paper and ramp")
    parser.add_argument("--suite", default=Args.suite,
                        help="suite name(s) or JSON file(s), comma-separated; a bare shipped name is the shipped "
                             "suite (refused while a file of that name is in the working directory: give the "
                             "file as ./NAME)")
    parser.add_argument("--out", default=Args.out)
    parser.add_argument("--overwrite", action="store_true", help="clear a non-empty --out first")
    parser.add_argument("--front", action="store_true", help="also sweep the paper controller's time_scale")
    parser.add_argument("--front-scales", default=Args.front_scales)
    parser.add_argument("--shield", action="store_true",
                        help="every shift policy acts through the safety shield (ddct_gym.shield); metrics.csv and "
                             "report.md gain the share of steps it changed")
    parser.add_argument("--trust-pickles", action="store_true",
                        help="load rl-zoo3 run folders, which are pickles (this runs any code they hold)")
    parser.add_argument("--cycle", help="drive cycles, comma-separated (wltc_3b, wltc_3a, nedc, ftp75): run "
                                        "DDCTDrive-v0 with SHIFT[+LAUNCH] policies instead of the suites")
    parser.add_argument("--cars", type=int, default=Args.cars, help="randomized cars per cycle (with --cycle)")
    parser.add_argument("--workers", type=int, default=Args.workers,
                        help="processes that step each shift suite's batch in shards (the same results; at most one "
                             "per scenario)")
    return parser


def parse_args(argv: list[str] | None = None) -> Args:
    ns = vars(_parser().parse_args(argv))
    return Args(**{**ns, "policy": ns["policy"] or Args().policy})


def policy_labels(specs: list[str]) -> dict[str, str]:
    """A unique label per policy spec: baselines by their spec, agent folders by their name, or
    by as many of their last (resolved) path parts as tell them apart (``a/agent``, ``b/agent``).
    The same policy given twice is an error."""
    folders = {s: Path(s).resolve().parts for s in specs if Path(s).is_dir()}
    seen: dict[Any, str] = {}
    for s in specs:
        key = folders.get(s, s)
        if key in seen:
            raise ValueError(f"policy {s!r} is given twice" + (f" (as {seen[key]!r})" if seen[key] != s else ""))
        seen[key] = s
    depth = dict.fromkeys(folders, 1)
    while True:
        labels = {s: "/".join(folders[s][-depth[s]:]) if s in folders else s for s in specs}
        groups = defaultdict(list)
        for s, label in labels.items():
            groups[_safe(label)].append(s)
        clashes = [g for g in groups.values() if len(g) > 1]
        if not clashes:
            return labels
        grown = False
        for group in clashes:
            for s in group:
                if s in folders and depth[s] < len(folders[s]) - 1:
                    depth[s] += 1
                    grown = True
        if not grown:
            raise ValueError(f"policies {', '.join(repr(s) for s in clashes[0])} cannot get distinct labels")


def label_of(spec: str, args: Args) -> str:
    """``spec``'s label (``policy_labels``); a baseline outside the policies asked for, its spec."""
    return args.labels.get(spec, spec)


def run(spec: str, scenarios: list[dict[str, Any]], trust_pickles: bool = False, shield: bool = False,
        workers: int = 1) -> RolloutResult:
    policy, wrap, env_kwargs = make_policy(spec, trust_pickles)
    if not shield:
        return rollout(policy, scenarios, env_kwargs, wrap=wrap, workers=workers)
    return rollout(policy, scenarios, {**env_kwargs, "shield": True}, wrap=wrap,
                   trace_keys=(*TRACE_KEYS, "shield_active"), workers=workers)


def shield_share(result: RolloutResult) -> float:
    """The share of the suite's control steps in which the shield changed the commands."""
    return float(np.nanmean(result.traces["shield_active"][:, 1:]))


def _front_scales(text: str) -> list[float]:
    try:
        scales = [float(x) for x in text.split(",")]
    except ValueError:
        scales = []
    if not scales or not all(math.isfinite(x) and x > 0 for x in scales):
        raise ValueError(f"--front-scales {text!r}: give comma-separated time_scale values > 0")
    return scales


def prepare(args: Args) -> tuple[list[str], dict[str, list[dict[str, Any]]]]:
    """Check every input before any work: (suite names, their scenarios). Sets ``args.labels``
    and ``args.sweep`` and clears ``--out`` (with ``--overwrite``). Raises ``ValueError``."""

    if not (type(args.workers) is int and args.workers >= 1):
        raise ValueError(f"--workers must be an integer >= 1, got {args.workers!r}")
    suite_names = [s.strip() for s in args.suite.split(",") if s.strip()]
    if not suite_names:
        raise ValueError(f"--suite {args.suite!r} names no suite: give paper, standard, robust or JSON files")
    if len(set(suite_names)) != len(suite_names):
        raise ValueError(f"--suite {args.suite!r} names a suite twice")
    stems: dict[str, str] = {}
    for name in suite_names:
        stem = Path(name).stem
        if stem in stems:
            raise ValueError(f"suites {stems[stem]!r} and {name!r} would share the name {stem!r} in the report")
        stems[stem] = name
    loaded = {name: suites.load(name) for name in suite_names}
    launches = [suites.is_launch_suite(s) for s in loaded.values()]
    if any(launches):
        if not all(launches):
            raise ValueError(f"--suite {args.suite!r} mixes shift and launch suites: evaluate them in separate runs")
        if args.workers > 1:
            raise ValueError("--workers shards the shift suites' batches; launch suites run in one process")
        if args.policy == ["paper", "ramp"]:  # the default policies are the shift baselines
            args.policy = ["launch"]
        for spec in args.policy:
            launch_agent(spec, args.trust_pickles)  # fails here, before any work, if it cannot load
        args.labels = policy_labels(args.policy)
    else:
        if "paper" not in loaded:
            loaded["paper"] = suites.load("paper")  # the Fig. 7/8 traces
        args.sweep = [f"paper:time_scale={x:g}" for x in _front_scales(args.front_scales)] if args.front else []
        args.labels = policy_labels(args.policy + [f for f in args.sweep if f not in args.policy])
        for spec in args.policy:
            make_policy(spec, args.trust_pickles)  # fails here, before any work, if it cannot load
    inputs = [path for path in (policy_path(p) for p in args.policy) if path is not None]
    _prepare_out(args, inputs + [Path(n) for n in suite_names if n not in suites.SUITES])
    return suite_names, loaded


def _prepare_out(args: Args, inputs: list[Path]) -> None:
    """Check ``--out`` and clear it (with ``--overwrite``), keeping the run's ``inputs``; lock it."""
    from agents.folder import check_clearable, check_out_folder, clear_folder, lock_folder

    out = Path(args.out)
    check_out_folder(out, "--out")
    if out.is_dir() and any(out.iterdir()):
        if not args.overwrite:
            raise ValueError(f"--out {out} is not empty: pass --overwrite to clear it, or choose another folder")
        check_clearable(out, "--out", keep=tuple(inputs))
    lock_folder(out, "--out")  # held until main ends: a second run into the same --out is refused
    if any(out.iterdir()):
        clear_folder(out, "--out", keep=tuple(inputs))


def run_launches(args: Args, suite_names: list[str], loaded: dict[str, list[dict[str, Any]]]) -> None:
    """Evaluate launch policies on launch suites (``ddct_gym.launch_report``)."""
    from baselines.launch_controller import LAUNCH_TIME_SCALES
    from ddct_gym.launch_report import evaluate_launches

    print(evaluate_launches(Path(args.out), {p: (lambda p=p: launch_agent(p, args.trust_pickles)) for p in args.policy},
                            {name: loaded[name] for name in suite_names},
                            list(LAUNCH_TIME_SCALES) if args.front else [], command_of(args)))


def cycle_policy(spec: str, trust_pickles: bool = False) -> Any:
    """A fresh ``WindowPolicies`` of a ``SHIFT[+LAUNCH]`` spec (see the module docstring)."""
    from baselines import PaperController
    from baselines.shift_frame import InShiftFrame
    from ddct_gym.drive_policy import WindowPolicies
    from ddct_gym.observation import SHIFT_SIZE, SHIFT_THERMAL_SIZE

    shift_spec, _, launch_spec = spec.partition("+")
    parts = []
    for role, part in (("shift", shift_spec), ("launch", launch_spec or "launch")):
        if part == "launch" or part.startswith("launch:"):
            if role == "shift":
                raise ValueError(f"policy {spec!r}: the launch controller drives launches, not shifts")
            parts.append((InShiftFrame(launch_policy(part)), SHIFT_SIZE))
            continue
        if role == "launch" and policy_path(part) is not None:  # a DDCTLaunch-v0 agent folder
            (policy, env_kwargs), wrap = launch_agent(part, trust_pickles), None
        else:
            policy, wrap, env_kwargs = make_policy(part, trust_pickles)
        if isinstance(policy, PaperController):  # see PaperGains.sync_on_crossing
            policy = PaperController(policy.time_scale, gains=policy.gains, sync_on_crossing=True)
        if wrap is not None or env_kwargs.get("action_mode", "shift" if policy_path(part) is None else "absolute") \
                != "shift":
            raise ValueError(f"policy {part!r} acts in the absolute mode or through an env wrapper; DDCTDrive-v0's "
                             "windows take shift-frame policies (action_mode='shift')")
        size = getattr(getattr(policy, "model", None), "observation_space", None)
        one = (size.shape[0] // getattr(policy, "frame_stack", 1),) if size is not None else None  # one step's
        parts.append((policy, SHIFT_THERMAL_SIZE if one == (SHIFT_THERMAL_SIZE,) else SHIFT_SIZE))
    (shift, shift_size), (launch, launch_size) = parts
    return WindowPolicies(shift, launch, shift_size, launch_size)


def run_cycles(args: Args) -> None:
    """Evaluate ``SHIFT[+LAUNCH]`` policies over whole drive cycles (``ddct_gym.cycle_report``)."""
    from agents.folder import unlock_folder
    from ddct_gym.cycle_report import evaluate_cycles
    from ddct_gym.cycles import cycle_argument

    try:
        cycles = [c.strip() for c in args.cycle.split(",") if c.strip()]
        if not cycles:
            raise ValueError("--cycle needs at least one cycle name")
        for name in cycles:
            cycle_argument(name)
        if args.cars < 1:
            raise ValueError(f"--cars must be >= 1, got {args.cars}")
        for spec in args.policy:
            cycle_policy(spec, args.trust_pickles)  # fails here, before any work, if it cannot load
        labels = policy_labels(args.policy)
        _prepare_out(args, [path for path in (policy_path(p.partition("+")[0]) for p in args.policy) if path])
    except (ValueError, OSError) as e:
        _fail(str(e))
    try:
        print(evaluate_cycles(Path(args.out), {labels[p]: (lambda p=p: cycle_policy(p, args.trust_pickles))
                                               for p in args.policy}, cycles, args.cars, command_of(args)))
    finally:
        unlock_folder(Path(args.out))


def command_of(args: Args) -> str:
    """The command line of an evaluation, for its report."""
    if args.cycle:
        options = [f"--cycle {args.cycle}", f"--cars {args.cars}"]
    else:
        options = [f"--suite {args.suite}", *(f"--{name}" for name in ("front", "shield") if getattr(args, name))]
    return " ".join(["python evaluate.py", *(f"--policy {p}" for p in args.policy), *options])


def policy_path(spec: str) -> Path | None:
    """The file or folder a policy spec reads (``rllib:DIR``'s DIR, an agent folder), else None."""
    path = Path(spec.removeprefix("rllib:"))
    return path if spec.startswith("rllib:") or path.exists() else None


def _fail(message: str) -> None:
    print(f"evaluate.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def main(argv: list[str] | None = None) -> None:
    from agents.folder import unlock_folder

    args = parse_args(argv)
    if args.cycle is not None:
        if args.workers != 1:
            _fail("--workers shards the shift suites' batches; drive cycles run in one process")
        run_cycles(args)
        return
    try:
        suite_names, loaded = prepare(args)
    except (ValueError, OSError) as e:
        _fail(str(e))
    try:
        if suites.is_launch_suite(loaded[suite_names[0]]):
            if args.shield:
                _fail("--shield applies to shift suites")
            run_launches(args, suite_names, loaded)
        else:
            run_all(args, suite_names, loaded)
    finally:
        unlock_folder(Path(args.out))


def run_all(args: Args, suite_names: list[str], loaded: dict[str, list[dict[str, Any]]]) -> None:
    """Run every job ``prepare`` checked; write the tables, figures and traces into ``--out``."""
    out = Path(args.out)
    (out / "traces").mkdir(parents=True, exist_ok=True)
    jobs = [(p, s) for s in suite_names for p in args.policy]
    jobs += [(spec, s) for s in suite_names for spec in args.sweep]
    jobs += [(p, "paper") for p in args.policy if "paper" not in suite_names]  # for the Fig. 7/8 traces
    jobs += [(CONTROLLER, s) for s in suite_names]  # for the comparison group by group
    results: dict[tuple[str, str], RolloutResult] = {}
    seconds: dict[tuple[str, str], float] = {}
    for spec, suite in tqdm(jobs, desc="evaluating", unit="run"):
        if (spec, suite) not in results:
            start = time.perf_counter()
            results[(spec, suite)] = run(spec, loaded[suite], args.trust_pickles, args.shield, args.workers)
            seconds[(spec, suite)] = time.perf_counter() - start

    rows = []
    for (spec, suite), result in results.items():
        if suite not in suite_names or not (spec in args.policy or spec in args.sweep):
            continue
        against = front_comparison(results, args, spec, suite) if args.front and spec not in args.sweep else {}
        rows.append({"policy": label_of(spec, args), "suite": Path(suite).stem, **summarize(result), **against,
                     **({"shield_share": shield_share(result)} if args.shield else {})})
        np.savez_compressed(out / "traces" / f"{_safe(label_of(spec, args))}__{_safe(Path(suite).stem)}.npz",
                            scenarios=json.dumps(result.scenarios), failure=np.array(result.failure),
                            **{f"trace_{k}": v for k, v in result.traces.items()},
                            **{f"metric_{k}": v for k, v in result.metrics.items()})
    controller = {suite: summarize_groups(results[(CONTROLLER, suite)]) for suite in suite_names}
    group_rows = [{"policy": label_of(spec, args), "suite": Path(suite).stem, "group": group, **summary,
                   "controller_comfort_share": controller[suite][group]["comfort_share"],
                   "controller_more_comfortable": controller[suite][group]["comfort_share"] > summary["comfort_share"]}
                  for (spec, suite), result in results.items() if suite in suite_names
                  and (spec in args.policy or spec in args.sweep)
                  for group, summary in summarize_groups(result).items()]
    metric_columns = (*COLUMNS, "shield_share") if args.shield else COLUMNS
    for name, columns, table in (("metrics.csv", metric_columns, rows), ("groups.csv", GROUP_COLUMNS, group_rows)):
        with open(out / name, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            for r in table:
                writer.writerow({k: int(r[k]) if k == "n" else r.get(k, "") for k in columns})
    write_report(out, rows, group_rows, results, args, suite_names, seconds, {n: len(loaded[n]) for n in suite_names})
    print((out / "report.md").read_text())


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", name)


def write_report(out: Path, rows: list[dict[str, Any]], group_rows: list[dict[str, Any]],
                 results: dict[tuple[str, str], RolloutResult], args: Args, suite_names: list[str],
                 seconds: dict[tuple[str, str], float], sizes: dict[str, int]) -> None:
    figures = paper_figures(out, results, args)
    lines = ["# Evaluation report", "", f"Command: `{command_of(args)}`", "",
             "Metrics, per shift and then averaged over the suite: success (the oncoming clutch locked, the "
             "off-going one released and the throttle back at the pedal, held for 200 ms, within 2 s and without "
             "stalling or over-revving the engine), peak and RMS jerk (m/s^3: the change of the vehicle's "
             f"acceleration per 10 ms step, divided by 10 ms), comfort share = shifts that succeed with peak |jerk| <= "
             f"{COMFORT_JERK:g} m/s^3 (a failed shift never counts), friction work (J: the energy both clutches "
             "dissipate while they slip) and "
             "normalized friction work (over the kinetic energy the engine side must shed or gain), shift duration "
             "(s; a failed shift counts 2.0), torque hole (N m: the deepest drop of the output torque below the lower "
             "of its values before and after the shift), vibration dose value of a - a_pre (m/s^1.75).", ""]
    for suite in suite_names:
        name = Path(suite).stem
        lines += [f"## Suite `{name}` ({sizes[suite]} shifts)", "",
                  "| policy | success | peak jerk mean | max | RMS jerk | comfort | friction work (J) | norm. work | "
                  "duration (s) | torque hole | VDV |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            if r["suite"] == name:
                lines.append(f"| {r['policy']} | {r['success_rate']:.1%} | {r['peak_jerk_mean']:.2f} | "
                             f"{r['peak_jerk_max']:.2f} | {r['rms_jerk_mean']:.2f} | {r['comfort_share']:.1%} | "
                             f"{r['friction_work_mean']:.0f} | {r['friction_work_norm_mean']:.2f} | "
                             f"{r['shift_duration_mean']:.2f} | {r['torque_hole_mean']:.1f} | {r['vdv_mean']:.3f} |")
        lines.append("")
        if args.shield:
            lines += ["Safety shield on: the share of control steps in which it changed the commands.", "",
                      "| policy | shield share |", "|---|---|"]
            lines += [f"| {r['policy']} | {r['shield_share']:.2%} |" for r in rows if r["suite"] == name] + [""]
        lines += group_table(group_rows, name, [label_of(p, args) for p in args.policy])
        bars = bar_figure(out, name, {label_of(p, args): results[(p, suite)] for p in args.policy})
        lines += [f"![{name} per shift type]({bars})", ""]
        if args.front:
            front_png = front_figure(out, name, results, args, suite)
            spread = per_shift_figure(out, name, results, args, suite)
            comfort = comfort_figure(out, name, results, args, suite)
            comfort_front = front_figure(out, name, results, args, suite, comfort=True)
            lines += [*front_table(results, args, suite), f"![{name} front]({front_png})", "",
                      *comfort_front_table(results, args, suite), f"![{name} comfort front]({comfort_front})", "",
                      f"![{name} per-shift savings]({spread})", "", f"![{name} comfort]({comfort})", ""]
    lines += ["## The paper's two shifts", ""] + [f"![{f}]({f})" for f in figures] + [""]
    lines += ["## Wall time per run (one batch on the native vector env)", "",
              "| policy | suite | s |", "|---|---|---|"]
    lines += [f"| {label_of(p, args)} | {Path(su).stem} | {t:.2f} |" for (p, su), t in seconds.items()] + [""]
    (out / "report.md").write_text("\n".join(lines))


def group_table(group_rows: list[dict[str, Any]], suite: str, labels: list[str]) -> list[str]:
    """The report's table of ``suite`` by kind of shift (``groups.csv``), for the policies asked for."""
    rows = [r for r in group_rows if r["suite"] == suite and r["policy"] in labels]
    worse = [r for r in rows if r["controller_more_comfortable"]]
    lines = [f"By kind of shift (power-off: pedal below {POWER_OFF_PEDAL:g}; power-on shifts also by pedal band). "
             f"Comfort beside the controller's at time_scale 1.0 on the same shifts; **controller** marks a group "
             f"where the controller keeps more shifts within {COMFORT_JERK:g} m/s^3.", "",
             "| policy | shifts | n | success | peak jerk mean | comfort | controller's comfort | friction work (J) | "
             "duration (s) |", "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['policy']} | {r['group']} | {int(r['n'])} | {r['success_rate']:.1%} | {r['peak_jerk_mean']:.2f} | "
              f"{r['comfort_share']:.0%} | {r['controller_comfort_share']:.0%}"
              f"{' **controller**' if r['controller_more_comfortable'] else ''} | {r['friction_work_mean']:.0f} | "
              f"{r['shift_duration_mean']:.2f} |" for r in rows]
    lines += ["", "Groups where the controller is more comfortable: "
              + ("; ".join(f"{r['policy']} in {r['group']} ({r['comfort_share']:.0%} against "
                           f"{r['controller_comfort_share']:.0%})" for r in worse) if worse else "none.")]
    return [*lines, ""]


def paper_figures(out: Path, results: dict[tuple[str, str], RolloutResult], args: Args) -> list[str]:
    import matplotlib.pyplot as plt

    names = []
    for index, (fname, title) in enumerate((("fig7_upshift_1-2.png", "1-2 upshift at 17.51 km/h, pedal 0.3"),
                                            ("fig8_downshift_2-1.png", "2-1 downshift at 7.069 km/h, pedal 0.3"))):
        fig = shift_figure({label_of(p, args): results[(p, "paper")].trace(index) for p in args.policy}, title=title)
        fig.savefig(out / fname, dpi=100)
        plt.close(fig)
        names.append(fname)
    return names


def bar_figure(out: Path, suite: str, results: dict[str, RolloutResult]) -> str:
    import matplotlib.pyplot as plt

    from ddct_gym.scenarios import SHIFTS

    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    width = 0.8 / max(len(results), 1)
    x = np.arange(len(SHIFTS))
    for k, (label, res) in enumerate(results.items()):
        shifts = np.array([s["shift"] for s in res.scenarios])
        for ax, key in zip(axes, ("peak_jerk", "friction_work"), strict=True):
            values = [res.metrics[key][shifts == s].mean() if (shifts == s).any() else np.nan for s in SHIFTS]
            ax.bar(x + (k - (len(results) - 1) / 2) * width, values, width, label=label)
    axes[0].axhline(10, color="grey", ls=":", lw=0.8)
    axes[0].set_ylabel("mean peak jerk (m/s$^3$)")
    axes[1].set_ylabel("mean friction work (J)")
    axes[1].set_xticks(x, SHIFTS)
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"suite {suite}: per shift type")
    fig.tight_layout()
    name = f"bars_{suite}.png"
    fig.savefig(out / name, dpi=100)
    plt.close(fig)
    return name


def front_points(results: dict[tuple[str, str], RolloutResult], args: Args, suite_key: str) -> list[dict[str, float]]:
    """The summaries of the controller's time_scale settings on one suite."""
    return [summarize(results[(spec, suite_key)]) for spec in args.sweep]


def front_comparison(results: dict[tuple[str, str], RolloutResult], args: Args, spec: str, suite_key: str
                     ) -> dict[str, float]:
    """A policy against the controller's front on one suite: ``below_front`` (mean friction work
    against the front at the policy's mean peak jerk) and the per-shift savings against each
    shift's own sweep (``baselines.front``)."""
    pts = front_points(results, args, suite_key)
    s = summarize(results[(spec, suite_key)])
    at = front_work(s["peak_jerk_mean"], np.array([p["peak_jerk_mean"] for p in pts]),
                    np.array([p["friction_work_mean"] for p in pts]))
    own = front.summary(per_shift(results, args, spec, suite_key))
    return {"front_work": at, "below_front": 1.0 - s["friction_work_mean"] / at, **own, **comfort_place(s, pts)}


def comfort_place(policy: dict[str, float], sweep: list[dict[str, float]]) -> dict[str, float]:
    """A policy's place against the controller's comfort front (share within the comfort bound
    against mean friction work, over the time_scale sweep): the sweep's best share, the front's
    work at the policy's share (NaN: no setting is that comfortable) and the share of it the
    policy saves."""
    at = comfort_front_work(policy["comfort_share"], np.array([p["comfort_share"] for p in sweep]),
                            np.array([p["friction_work_mean"] for p in sweep]))
    return {"controller_best_comfort": max(p["comfort_share"] for p in sweep), "comfort_front_work": at,
            "below_comfort_front": 1.0 - policy["friction_work_mean"] / at}


def per_shift(results: dict[tuple[str, str], RolloutResult], args: Args, spec: str, suite_key: str) -> np.ndarray:
    """Each shift's saving against the controller's own sweep on that shift."""
    sweep = [results[(s, suite_key)].metrics for s in args.sweep]
    m = results[(spec, suite_key)].metrics
    return front.per_shift_savings(m["peak_jerk"], m["friction_work"], np.array([r["peak_jerk"] for r in sweep]),
                                   np.array([r["friction_work"] for r in sweep]))


def per_shift_figure(out: Path, suite: str, results: dict[tuple[str, str], RolloutResult], args: Args,
                     suite_key: str) -> str:
    """The distribution of per-shift savings of every policy (sorted, as a cumulative share)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for spec in args.policy:
        savings = np.sort(per_shift(results, args, spec, suite_key))
        ax.plot(savings, np.arange(1, savings.size + 1) / savings.size, label=label_of(spec, args))
    ax.axvline(0.0, color="k", lw=0.8)
    return _finish(fig, ax, out / f"per_shift_{suite}.png", f"suite {suite}: per-shift savings",
                   "friction work saved against the shift's own controller front (share)",
                   "share of shifts with at most that saving")


def comfort_figure(out: Path, suite: str, results: dict[tuple[str, str], RolloutResult], args: Args,
                   suite_key: str) -> str:
    """Per policy and sweep setting, one bar of the suite's shifts: completed within the comfort
    bound, completed above it, failed (which never count as within it)."""
    import matplotlib.pyplot as plt

    specs = [*args.policy, *(s for s in args.sweep if s not in args.policy)]
    labels, parts = [], []
    for spec in specs:
        m = results[(spec, suite_key)].metrics
        ok, within = np.asarray(m["success"], dtype=bool), np.asarray(m["comfort"], dtype=bool)
        labels.append(label_of(spec, args))
        parts.append((within.sum(), (ok & ~within).sum(), (~ok).sum()))
    counts = np.array(parts, dtype=float).T
    fig, ax = plt.subplots(figsize=(7, 0.3 * len(specs) + 2.0))
    rows = np.arange(len(specs))[::-1]
    left = np.zeros(len(specs))
    for values, name, color in zip(counts, (f"completed, peak <= {COMFORT_JERK:g} m/s$^3$",
                                            f"completed, peak > {COMFORT_JERK:g} m/s$^3$", "failed"),
                                   ("tab:green", "tab:orange", "tab:gray"), strict=True):
        ax.barh(rows, values, left=left, color=color, label=name)
        left += values
    for row, within in zip(rows, counts[0], strict=True):
        ax.annotate(f"{within:.0f}", (within, row), xytext=(-3, 0), textcoords="offset points", ha="right",
                    va="center", fontsize=7, color="white")
    ax.set_yticks(rows, labels, fontsize=8)
    return _finish(fig, ax, out / f"comfort_{suite}.png", f"suite {suite}: shifts within the comfort bound",
                   "shifts", "", legend={"loc": "upper center", "bbox_to_anchor": (0.5, -0.09), "ncol": 3})


def _finish(fig: Any, ax: Any, path: Path, title: str, xlabel: str, ylabel: str,
            legend: dict[str, Any] | None = None) -> str:
    """Label, save and close a one-axes figure (``legend``: ``ax.legend``'s placement); its file name."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, **(legend or {}))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path.name


def front_table(results: dict[tuple[str, str], RolloutResult], args: Args, suite_key: str) -> list[str]:
    """Each policy against the controller's time_scale front at its own mean peak jerk, and
    whether it meets the target (``ddct_gym.suites.meets_target``): every shift succeeds, at
    least ``TARGET_COMFORT`` of them within the comfort bound, and a mean friction work at least
    ``TARGET_BELOW_FRONT`` below the front's at the same mean peak jerk."""
    lines = [f"Against the paper controller's front (time_scale {args.front_scales}; linear between its points, "
             f"its nearest end beyond them). Target: {suites.target_text()}.", "",
             "Per shift: the saving against that shift's own sweep at the policy's peak jerk on it (mean, median, "
             "and the share of shifts at or below their own front).", "",
             "| policy | peak jerk mean | friction work (J) | front at that jerk (J) | below the front | "
             "per-shift saving mean / median | at or below own front | comfort | success | target |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for spec in args.policy:
        s, own = summarize(results[(spec, suite_key)]), front_comparison(results, args, spec, suite_key)
        met = suites.meets_target(s["success_rate"], s["comfort_share"], own["below_front"])
        lines.append(f"| {label_of(spec, args)} | {s['peak_jerk_mean']:.2f} | {s['friction_work_mean']:.0f} | "
                     f"{own['front_work']:.0f} | {own['below_front']:+.1%} | {own['per_shift_saving_mean']:+.1%} / "
                     f"{own['per_shift_saving_median']:+.1%} | {own['at_or_below_own_front']:.0%} | "
                     f"{s['comfort_share']:.1%} | {s['success_rate']:.1%} | {'met' if met else 'no'} |")
    return [*lines, ""]


def comfort_front_table(results: dict[tuple[str, str], RolloutResult], args: Args, suite_key: str) -> list[str]:
    """Each policy against the controller's comfort front: its share within the comfort bound
    beside the sweep's best, and its friction work against the least of the settings that are at
    least as comfortable (``comfort_place``)."""
    pts = front_points(results, args, suite_key)
    lines = [f"Against the controller's comfort front (share of shifts completed within {COMFORT_JERK:g} m/s^3 "
             "against mean friction work, over the same sweep). A policy dominates it when it is at least as "
             "comfortable as the best setting and needs less friction work than every setting that is as "
             "comfortable; beyond the front, no setting is.", "",
             "| policy | comfort | controller's best | friction work (J) | front at that comfort (J) | "
             "below the comfort front |", "|---|---|---|---|---|---|"]
    for spec in args.policy:
        s = summarize(results[(spec, suite_key)])
        place = comfort_place(s, pts)
        at = "beyond" if math.isnan(place["comfort_front_work"]) else f"{place['comfort_front_work']:.0f}"
        below = "beyond" if math.isnan(place["below_comfort_front"]) else f"{place['below_comfort_front']:+.1%}"
        lines.append(f"| {label_of(spec, args)} | {s['comfort_share']:.1%} | {place['controller_best_comfort']:.1%} | "
                     f"{s['friction_work_mean']:.0f} | {at} | {below} |")
    return [*lines, ""]


def front_figure(out: Path, suite: str, results: dict[tuple[str, str], RolloutResult], args: Args,
                 suite_key: str, comfort: bool = False) -> str:
    """The controller's sweep in (mean peak jerk, or with ``comfort`` the share within the comfort
    bound, against mean friction work), every other policy as a point."""
    import matplotlib.pyplot as plt

    def x(s: dict[str, float]) -> float:
        return 100 * s["comfort_share"] if comfort else s["peak_jerk_mean"]

    scales, pts = _front_scales(args.front_scales), front_points(results, args, suite_key)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot([x(p) for p in pts], [p["friction_work_mean"] for p in pts], "o-", color="k",
            label="paper controller, time_scale sweep")
    for scale, p in zip(scales, pts, strict=True):
        ax.annotate(f"{scale:g}", (x(p), p["friction_work_mean"]), fontsize=7, xytext=(3, 3),
                    textcoords="offset points")
    for spec in args.policy:
        s = summarize(results[(spec, suite_key)])
        ax.plot(x(s), s["friction_work_mean"], "*", ms=12, label=label_of(spec, args))
    if comfort:
        return _finish(fig, ax, out / f"comfort_front_{suite}.png", f"suite {suite}: comfort versus friction work",
                       f"shifts completed within {COMFORT_JERK:g} m/s$^3$ (%)", "mean friction work (J)")
    return _finish(fig, ax, out / f"front_{suite}.png", f"suite {suite}: jerk versus friction work",
                   "mean peak jerk (m/s$^3$)", "mean friction work (J)")


if __name__ == "__main__":
    main()
