"""The evaluation of launch suites for ``evaluate.py``: one table, traces and the launch front.

``evaluate.py --suite launch,launch_abuse --policy launch [--front]`` runs every policy on each
launch suite (``ddct_gym.launch_rollout``) and writes into ``--out``: ``metrics.csv`` (one row
per policy and suite, ``LAUNCH_COLUMNS``), ``report.md``, ``traces/<policy>__<suite>.npz`` and,
with ``--front``, ``front_<suite>.png``: the launch controller's ``time_scale`` sweep
(``baselines.launch_controller.LAUNCH_TIME_SCALES``) as its jerk-versus-friction-work front,
every other policy as a point.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ddct_gym.launch_rollout import launch_rollout, summarize_launches
from ddct_gym.rollout import RolloutResult

LAUNCH_COLUMNS = ("policy", "suite", "n", "success_rate", "peak_jerk_mean", "peak_jerk_max", "rms_jerk_mean",
                  "comfort_share", "friction_work_mean", "launch_duration_mean", "temp_rise_mean", "peak_temp_max",
                  "end_bulk_temp_max", "min_mu")


def sweep_label(scale: float) -> str:
    return f"launch:time_scale={scale:g}"


def evaluate_launches(out: Path, policies: dict[str, Callable[[], tuple[Any, dict[str, Any]]]],
                      loaded: dict[str, list[dict[str, Any]]], front_scales: list[float], command: str) -> str:
    """Run every policy (label: a factory of a fresh policy and the env arguments it acts
    under) and, with ``front_scales``, the launch controller's sweep on every launch suite;
    write the tables, traces and figures into ``out``. Returns the report's text."""
    from baselines.launch_controller import LaunchController

    (out / "traces").mkdir(parents=True, exist_ok=True)
    runs = dict(policies)
    runs.update({sweep_label(x): (lambda x=x: (LaunchController(time_scale=x), {})) for x in front_scales})
    results = {(label, suite): _run(make, scenarios) for suite, scenarios in loaded.items()
               for label, make in runs.items()}
    rows = []
    for (label, suite), result in results.items():
        name = Path(suite).stem
        rows.append({"policy": label, "suite": name, **summarize_launches(result)})
        np.savez_compressed(out / "traces" / f"{_safe(label)}__{_safe(name)}.npz",
                            scenarios=json.dumps(result.scenarios), failure=np.array(result.failure),
                            **{f"trace_{k}": v for k, v in result.traces.items()},
                            **{f"metric_{k}": v for k, v in result.metrics.items()})
    with open(out / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=LAUNCH_COLUMNS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: int(r[k]) if k == "n" else r[k] for k in LAUNCH_COLUMNS})
    lines = ["# Launch evaluation report", "", f"Command: `{command}`", "",
             "Per launch, then over the suite: success (CL1 locked, CL2 open and the throttle back at the pedal, "
             "held for 200 ms, within 5 s and without stalling), peak and RMS jerk (m/s^3), comfort share (launches "
             "that succeed within 10 m/s^3), friction work (J), launch duration (s; a failure counts 5), the peak "
             "rise of the hotter interface over its start (C), the hottest interface and the hottest CL1 pressure "
             "plate at the end (C), and the lowest CL1 kinetic friction coefficient.", ""]
    for suite, scenarios in loaded.items():
        name = Path(suite).stem
        lines += [f"## Suite `{name}` ({len(scenarios)} launches)", "",
                  "| policy | success | peak jerk mean | max | comfort | friction work (J) | duration (s) | "
                  "interface rise (C) | peak interface (C) | end bulk (C) | lowest mu |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            if r["suite"] == name:
                lines.append(f"| {r['policy']} | {r['success_rate']:.1%} | {r['peak_jerk_mean']:.2f} | "
                             f"{r['peak_jerk_max']:.2f} | {r['comfort_share']:.1%} | {r['friction_work_mean']:.0f} | "
                             f"{r['launch_duration_mean']:.2f} | {r['temp_rise_mean']:.1f} | "
                             f"{r['peak_temp_max']:.1f} | {r['end_bulk_temp_max']:.1f} | {r['min_mu']:.3f} |")
        lines.append("")
        if front_scales:
            png = front_figure(out, name, {k[0]: v for k, v in results.items() if k[1] == suite}, front_scales,
                               list(policies))
            lines += [f"![{name} launch front]({png})", ""]
    text = "\n".join(lines)
    (out / "report.md").write_text(text)
    return text


def _run(make: Callable[[], tuple[Any, dict[str, Any]]], scenarios: list[dict[str, Any]]) -> RolloutResult:
    policy, env_kwargs = make()
    return launch_rollout(policy, scenarios, env_kwargs)


def front_figure(out: Path, suite: str, results: dict[str, RolloutResult], scales: list[float],
                 policies: list[str]) -> str:
    """The sweep's (mean peak jerk, mean friction work) front and each policy as a point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [summarize_launches(results[sweep_label(x)]) for x in scales]
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot([p["peak_jerk_mean"] for p in pts], [p["friction_work_mean"] for p in pts], "o-", color="k",
            label="launch controller, time_scale sweep")
    for x, p in zip(scales, pts, strict=True):
        ax.annotate(f"{x:g}", (p["peak_jerk_mean"], p["friction_work_mean"]), fontsize=7, xytext=(3, 3),
                    textcoords="offset points")
    for label in policies:
        s = summarize_launches(results[label])
        ax.plot(s["peak_jerk_mean"], s["friction_work_mean"], "*", ms=12, label=label)
    ax.set_xlabel("mean peak jerk (m/s$^3$)")
    ax.set_ylabel("mean friction work (J)")
    ax.set_title(f"suite {suite}: launch jerk versus friction work")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / f"front_{suite}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", name)
