"""evaluate.py end to end on a small custom suite: every column filled, deterministic, figures."""

import csv
import json

import numpy as np
import pytest

import evaluate
from ddct_gym import suites
from ddct_gym.metrics import front_work


@pytest.fixture(scope="module")
def small_suite(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "small.json"
    scenarios = [{"shift": "1-2", "pedal": 0.3, "seed": 7}, {"shift": "3-2", "pedal": 0.6, "seed": 8},
                 {"shift": "4-5", "pedal": 0.0, "grade": 0.03, "params": {"vehicle_mass": 1800.0}, "seed": 9}]
    suites.save(scenarios, path)
    return path


def _run(out, suite, *extra):
    evaluate.main(["--policy", "paper", "--policy", "ramp", "--suite", str(suite), "--out", str(out), *extra])
    with open(out / "metrics.csv") as f:
        return list(csv.DictReader(f))


def test_evaluation_writes_a_full_report(small_suite, tmp_path):
    rows = _run(tmp_path, small_suite, "--front", "--front-scales", "0.8,1.0,1.4")
    assert [r["policy"] for r in rows] == ["paper", "ramp", "paper:time_scale=0.8", "paper:time_scale=1",
                                           "paper:time_scale=1.4"]
    for r in rows:
        assert set(r) == set(evaluate.COLUMNS)
        assert r["suite"] == "small" and r["n"] == "3"
        for k in evaluate.COLUMNS[2:]:
            assert np.isfinite(float(r[k])), (r["policy"], k)
    report = (tmp_path / "report.md").read_text()
    assert "## Suite `small` (3 shifts)" in report and "| paper |" in report and "| ramp |" in report
    # The default knob is a point of the front: 0 % below it, target not met.
    work = float(rows[0]["friction_work_mean"])
    assert f"| paper | {float(rows[0]['peak_jerk_mean']):.2f} | {work:.0f} | {work:.0f} | +0.0% |" in report
    for name in ("fig7_upshift_1-2.png", "fig8_downshift_2-1.png", "bars_small.png", "front_small.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    traces = np.load(tmp_path / "traces" / "paper__small.npz")
    assert json.loads(str(traces["scenarios"]))[2]["params"] == {"vehicle_mass": 1800.0}
    assert traces["trace_jerk"].shape[0] == 3 and np.isfinite(traces["metric_peak_jerk"]).all()
    # The peak jerk of the table is the one of the exported traces.
    peak = np.nanmax(np.abs(traces["trace_jerk"]), axis=1).mean()
    assert float(rows[0]["peak_jerk_mean"]) == pytest.approx(peak, rel=1e-9)


def test_two_runs_give_identical_tables(small_suite, tmp_path):
    first = _run(tmp_path / "a", small_suite)
    second = _run(tmp_path / "b", small_suite)
    assert first == second


def test_unknown_policy_and_suite_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate.make_policy("pid-of-my-dreams")
    with pytest.raises(ValueError, match="no suite"):
        evaluate.main(["--policy", "ramp", "--suite", "nonexistent", "--out", str(tmp_path)])


def test_front_is_interpolated_by_jerk_and_held_beyond_its_ends():
    jerk, work = np.array([3.0, 1.0, 2.0]), np.array([1000.0, 3000.0, 2000.0])  # any order
    assert front_work(1.5, jerk, work) == pytest.approx(2500.0)
    assert front_work(2.5, jerk, work) == pytest.approx(1500.0)
    assert front_work(9.0, jerk, work) == 1000.0 and front_work(0.1, jerk, work) == 3000.0
