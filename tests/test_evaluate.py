"""evaluate.py end to end on a small custom suite: every column filled, deterministic, figures;
and inputs that are refused with one line instead of a wrong or partial report."""

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
from test_agent_loading_safety import make_agent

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
        against = ("below_front", "per_shift_saving_mean", "per_shift_saving_median", "at_or_below_own_front",
                   "controller_best_comfort", "comfort_front_work", "below_comfort_front")
        for k in evaluate.COLUMNS[2:]:
            if k in against and r["policy"].startswith("paper:time_scale="):
                assert r[k] == "", (r["policy"], k)  # the sweep is the yardstick, not a policy against it
            else:
                assert np.isfinite(float(r[k])), (r["policy"], k)
    report = (tmp_path / "report.md").read_text()
    assert "## Suite `small` (3 shifts)" in report and "| paper |" in report and "| ramp |" in report
    # The default knob is a point of the front: 0 % below it, target not met.
    work = float(rows[0]["friction_work_mean"])
    assert f"| paper | {float(rows[0]['peak_jerk_mean']):.2f} | {work:.0f} | {work:.0f} | +0.0% |" in report
    # The comfort front: the default knob is one of its settings, so it sits on or above the front.
    best = max(float(r["comfort_share"]) for r in rows[2:])
    assert float(rows[0]["controller_best_comfort"]) == best == float(rows[1]["controller_best_comfort"])
    assert float(rows[0]["below_comfort_front"]) <= 0.0 and "| policy | comfort | controller's best |" in report
    for name in ("fig7_upshift_1-2.png", "fig8_downshift_2-1.png", "bars_small.png", "front_small.png",
                 "comfort_front_small.png", "per_shift_small.png", "comfort_small.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    traces = np.load(tmp_path / "traces" / "paper__small.npz")
    assert json.loads(str(traces["scenarios"]))[2]["params"] == {"vehicle_mass": 1800.0}
    assert traces["trace_jerk"].shape[0] == 3 and np.isfinite(traces["metric_peak_jerk"]).all()
    # The peak jerk of the table is the one of the exported traces.
    peak = np.nanmax(np.abs(traces["trace_jerk"]), axis=1).mean()
    assert float(rows[0]["peak_jerk_mean"]) == pytest.approx(peak, rel=1e-9)


def test_groups_split_the_suite_by_kind_of_shift(small_suite, tmp_path):
    _run(tmp_path, small_suite)
    with open(tmp_path / "groups.csv") as f:
        groups = [r for r in csv.DictReader(f) if r["policy"] == "paper"]
    # small.json: a 1-2 at pedal 0.3, a 3-2 at 0.6 and a 4-5 at pedal 0.
    assert [(r["group"], r["n"]) for r in groups] == [
        ("power-off", "1"), ("power-on upshift", "1"), ("power-on downshift", "1"),
        ("power-on upshift, pedal < 0.4", "1"), ("power-on downshift, pedal 0.4-0.7", "1")]
    traces = np.load(tmp_path / "traces" / "paper__small.npz")
    for r, shift in zip(groups, (2, 0, 1, 0, 1), strict=True):  # each group's one shift, by its index in the suite
        assert float(r["peak_jerk_mean"]) == traces["metric_peak_jerk"][shift]
        assert float(r["friction_work_mean"]) == traces["metric_friction_work"][shift]
        assert float(r["success_rate"]) == float(traces["metric_success"][shift])
        # paper is the controller at time_scale 1.0: never behind itself
        assert r["controller_comfort_share"] == r["comfort_share"] and r["controller_more_comfortable"] == "False"
    report = (tmp_path / "report.md").read_text()
    assert "| paper | power-on downshift | 1 |" in report


def test_groups_mark_where_the_controller_is_more_comfortable(small_suite, tmp_path):
    _run(tmp_path, small_suite)
    with open(tmp_path / "groups.csv") as f:
        rows = {(r["policy"], r["group"]): r for r in csv.DictReader(f)}
    report = (tmp_path / "report.md").read_text()
    marked = []
    for (policy, group), r in rows.items():
        controller = rows[("paper", group)]
        assert r["controller_comfort_share"] == controller["comfort_share"]
        behind = float(controller["comfort_share"]) > float(r["comfort_share"])
        assert r["controller_more_comfortable"] == str(behind)
        if behind:
            marked.append(policy)
            assert f"{policy} in {group} (" in report
    assert marked and set(marked) == {"ramp"}  # the open-loop ramp jerks; paper is never behind itself
    assert "**controller**" in report


def test_groups_compare_with_the_controller_even_when_it_is_not_asked_for(small_suite, tmp_path):
    evaluate.main(["--policy", "ramp", "--suite", str(small_suite), "--out", str(tmp_path)])
    with open(tmp_path / "metrics.csv") as f:
        assert [r["policy"] for r in csv.DictReader(f)] == ["ramp"]
    with open(tmp_path / "groups.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} == {"ramp"} and all(r["controller_comfort_share"] != "" for r in rows)


def test_group_summaries_are_means_over_their_shifts():
    from ddct_gym.rollout import RolloutResult, summarize, summarize_groups
    metrics = {k: np.array([1.0, 3.0, 8.0, 2.0]) for k in ("peak_jerk", "rms_jerk", "friction_work",
                                                         "friction_work_norm", "shift_duration", "torque_hole", "vdv")}
    metrics["success"] = np.array([True, False, True, True])
    metrics["comfort"] = metrics["peak_jerk"] <= 5
    result = RolloutResult([{}] * 4, metrics, {}, [""] * 4,
                           ["power-off", "power-on downshift", "power-off", "power-on downshift"],
                           ["power-off", "power-on downshift, pedal > 0.7", "power-off",
                            "power-on downshift, pedal < 0.4"])
    groups = summarize_groups(result)
    assert list(groups) == ["power-off", "power-on downshift", "power-on downshift, pedal < 0.4",
                            "power-on downshift, pedal > 0.7"]  # no upshift in it: no row
    assert groups["power-on downshift, pedal > 0.7"]["peak_jerk_mean"] == 3.0
    assert groups["power-off"]["peak_jerk_mean"] == 4.5 and groups["power-off"]["peak_jerk_max"] == 8.0
    assert groups["power-off"]["comfort_share"] == 0.5 and groups["power-off"]["n"] == 2
    assert groups["power-on downshift"]["success_rate"] == 0.5
    assert summarize(result)["friction_work_mean"] == 3.5


def test_two_runs_give_identical_tables(small_suite, tmp_path):
    first = _run(tmp_path / "a", small_suite)
    second = _run(tmp_path / "b", small_suite)
    assert first == second


def _error(capsys, argv):
    """evaluate.main's one-line error for ``argv`` (exit status 2)."""
    capsys.readouterr()  # what earlier calls printed
    with pytest.raises(SystemExit) as exit_info:
        evaluate.main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.startswith("evaluate.py: error: ") and err.count("\n") == 1, err
    return err


def test_unknown_policy_and_suite_are_clear_errors(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate.make_policy("pid-of-my-dreams")
    assert "no suite 'nonexistent'" in _error(capsys, ["--policy", "ramp", "--suite", "nonexistent", "--out",
                                                       str(tmp_path)])
    assert "unknown policy 'runs/missing' (no folder runs/missing)" in _error(
        capsys, ["--policy", "runs/missing", "--suite", "paper", "--out", str(tmp_path / "o")])
    assert "time_scale must be a finite number > 0" in _error(
        capsys, ["--policy", "paper:time_scale=-1", "--suite", "paper", "--out", str(tmp_path / "o")])
    assert "names no suite" in _error(capsys, ["--policy", "ramp", "--suite", ",", "--out", str(tmp_path / "o")])
    assert "--front-scales" in _error(capsys, ["--policy", "ramp", "--suite", "paper", "--front", "--front-scales",
                                               "0.5,x", "--out", str(tmp_path / "o")])
    assert not (tmp_path / "o").exists()  # nothing written before the inputs are checked


def test_malformed_suites_name_the_file_and_the_scenario(tmp_path, capsys):
    broken = tmp_path / "broken.json"
    broken.write_text('[{"shift": "1-2", "seed": 1},')
    assert f"{broken}: not valid JSON" in _error(capsys, ["--suite", str(broken), "--out", str(tmp_path / "o")])
    for scenario, message in (({"shift": "1-2", "pedal": 1.5, "seed": 2}, "pedal must be in [0, 1], got 1.5"),
                              ({"shift": "1-7", "seed": 2}, "unknown shift '1-7'"),
                              ({"shift": "1-2", "seed": 2, "speed": 20}, "unknown key(s) ['speed']"),
                              ({"shift": "1-2", "seed": -2}, "'seed' must be a non-negative integer"),
                              ({"shift": "1-2", "pedal": "0.3", "seed": 2}, "'pedal' must be a finite number"),
                              ({"shift": "1-2", "seed": 2, "speed_kmh": 200.0}, "starts the engine at"),
                              ({"shift": "1-2", "seed": 2, "params": {"vehicle_mass": -1}}, "vehicle_mass")):
        path = tmp_path / "suite.json"
        path.write_text(json.dumps([{"shift": "2-1", "pedal": 0.3, "seed": 1}, scenario]))
        err = _error(capsys, ["--suite", str(path), "--out", str(tmp_path / "o")])
        assert f"{path}: scenario 1: " in err and message in err, err
        with pytest.raises(ValueError, match=re.escape(f"{path}: scenario 1: ")):
            suites.load(path)


def test_a_non_empty_out_is_refused_unless_overwritten(small_suite, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "stale.npz").write_text("from an earlier run")
    assert "not empty" in _error(capsys, ["--policy", "ramp", "--suite", str(small_suite), "--out", str(out)])
    assert (out / "stale.npz").exists()
    evaluate.main(["--policy", "ramp", "--suite", str(small_suite), "--out", str(out), "--overwrite"])
    assert not (out / "stale.npz").exists() and (out / "report.md").exists()
    agent = out / "agent"
    make_agent(agent)  # an input inside --out is never cleared away
    assert "an input of this command" in _error(capsys, ["--policy", str(agent), "--suite", str(small_suite),
                                                         "--out", str(out), "--overwrite"])
    assert (agent / "policy.pth").exists()


def test_agent_labels_are_unique(tmp_path, capsys):
    a, b = tmp_path / "a" / "agent", tmp_path / "b" / "agent"
    make_agent(a, seed=1)
    make_agent(b, seed=2)
    labels = evaluate.policy_labels([str(a), str(b), "paper"])
    assert labels[str(a)] == "a/agent" and labels[str(b)] == "b/agent" and labels["paper"] == "paper"
    assert evaluate.policy_labels([str(a)])[str(a)] == "agent"
    paper_folder = tmp_path / "paper"
    make_agent(paper_folder)
    assert evaluate.policy_labels(["paper", str(paper_folder)])[str(paper_folder)] == f"{tmp_path.name}/paper"
    with pytest.raises(ValueError, match="given twice"):
        evaluate.policy_labels([str(a), str(tmp_path / "b" / ".." / "a" / "agent")])
    out = tmp_path / "out"
    evaluate.main(["--policy", str(a), "--policy", str(b), "--suite", "paper", "--out", str(out)])
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["policy"] for r in rows] == ["a/agent", "b/agent"] and rows[0] != rows[1]
    assert sorted(p.name for p in (out / "traces").iterdir()) == ["a_agent__paper.npz", "b_agent__paper.npz"]
    assert "given twice" in _error(capsys, ["--policy", "paper", "--policy", "paper", "--out", str(tmp_path / "o")])


def test_agent_folders_that_cannot_load_are_one_line_errors(tmp_path, capsys):
    agent = tmp_path / "agent"
    make_agent(agent, norm_obs=True)
    (agent / "normalization.json").unlink()
    err = _error(capsys, ["--policy", str(agent), "--suite", "paper", "--out", str(tmp_path / "o")])
    assert "trained with observation normalization" in err
    make_agent(agent)
    (agent / "policy.pth").unlink()
    assert f"{agent}: policy.pth is missing" in _error(capsys, ["--policy", str(agent), "--suite", "paper",
                                                               "--out", str(tmp_path / "o")])
    make_agent(agent)
    config = json.loads((agent / "config.json").read_text())
    (agent / "config.json").write_text(json.dumps({**config, "algo": "sac"}))
    assert "says algo 'sac'" in _error(capsys, ["--policy", str(agent), "--suite", "paper", "--out",
                                               str(tmp_path / "o")])
    (agent / "config.json").unlink()
    (agent / "policy.pth").unlink()
    (agent / "DDCTShift-v0.zip").write_bytes(b"PK")  # an rl-zoo3 run folder: pickles only
    err = _error(capsys, ["--policy", str(agent), "--suite", "paper", "--out", str(tmp_path / "o")])
    assert "python -m agents.loading convert" in err and "--trust-pickles" in err


def test_report_defines_its_terms_and_uses_the_target_constants(small_suite, tmp_path, monkeypatch):
    _run(tmp_path / "a", small_suite, "--front", "--front-scales", "0.8,1.0,1.4")
    report = (tmp_path / "a" / "report.md").read_text()
    assert not re.search("DESIGN" + r"\.md|issue [0-9]", report, re.IGNORECASE)
    assert "friction work (J: the energy both clutches dissipate while they slip)" in report
    assert f"comfort >= {suites.TARGET_COMFORT:.0%}".replace("%", " %") in report
    assert re.search(r"\| paper \| .* \| no \|", report)  # on its own front: 0 % below, not 15 %
    monkeypatch.setattr(suites, "TARGET_BELOW_FRONT", -1.0)
    _run(tmp_path / "b", small_suite, "--front", "--front-scales", "0.8,1.0,1.4")
    report = (tmp_path / "b" / "report.md").read_text()
    assert "friction work >= -100 % below the front" in report and re.search(r"\| paper \| .* \| met \|", report)


def test_front_is_interpolated_by_jerk_and_held_beyond_its_ends():
    jerk, work = np.array([3.0, 1.0, 2.0]), np.array([1000.0, 3000.0, 2000.0])  # any order
    assert front_work(1.5, jerk, work) == pytest.approx(2500.0)
    assert front_work(2.5, jerk, work) == pytest.approx(1500.0)
    assert front_work(9.0, jerk, work) == 1000.0 and front_work(0.1, jerk, work) == 3000.0


def test_the_report_never_rounds_a_failure_away(tmp_path):
    """A suite where the controller fails one shift in three: the tables say 66.7 %, not 67 %,
    so that one failure in 200 never reads as 100 %."""
    failing = suites.load("realistic")[110]  # a stall up a climb, with its own seed (its sensor noise)
    path = tmp_path / "three.json"
    suites.save([failing, {"shift": "1-2", "pedal": 0.3, "seed": 2},
                 {"shift": "2-3", "pedal": 0.3, "seed": 3}], path)
    evaluate.main(["--policy", "paper", "--suite", str(path), "--out", str(tmp_path / "out")])
    report = (tmp_path / "out" / "report.md").read_text()
    assert "| paper | 66.7% |" in report and "| paper | power-off | 1 | 0.0% |" in report


def test_launch_suites_write_their_table_and_front(tmp_path, capsys):
    suite = tmp_path / "launches.json"
    suites.save([{"pedal": 0.6, "grade": 0.0, "seed": 1}, {"pedal": 0.8, "grade": 0.05, "seed": 2},
                 {"pedal": 0.8, "grade": 0.05, "seed": 3, "after_previous_s": 5.0}], suite)
    out = tmp_path / "out"
    evaluate.main(["--suite", str(suite), "--front", "--out", str(out)])
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    from baselines.launch_controller import LAUNCH_TIME_SCALES
    from ddct_gym.launch_report import LAUNCH_COLUMNS

    assert list(rows[0]) == list(LAUNCH_COLUMNS) and len(rows) == 1 + len(LAUNCH_TIME_SCALES)
    assert rows[0]["policy"] == "launch" and float(rows[0]["success_rate"]) == 1.0
    # the chained launch starts from what the one before left after 5 s: warmer than the default start
    traces = np.load(out / "traces" / "launch__launches.npz")
    assert traces["metric_start_temp"][2] > traces["metric_start_temp"][1] + 2.0
    assert (out / "front_launches.png").is_file() and "launch front" in (out / "report.md").read_text()
    capsys.readouterr()
    launch_agent = Path(evaluate.__file__).parent / "agents" / "pretrained" / "ppo_launch"
    for argv, message in ((["--suite", f"{suite},standard"], "mixes shift and launch"),
                          (["--suite", str(suite), "--policy", "paper"], "does not drive launches"),
                          (["--suite", "paper", "--policy", str(launch_agent)], "is a DDCTLaunch-v0 agent")):
        with pytest.raises(SystemExit):
            evaluate.main([*argv, "--out", str(tmp_path / "other")])
        assert message in capsys.readouterr().err
    assert not (tmp_path / "other").exists()


def test_a_drive_takes_a_launch_agent_in_its_launch_windows_only():
    from ddct_gym.drive_policy import WindowPolicies

    launch_agent = str(Path(evaluate.__file__).parent / "agents" / "pretrained" / "ppo_launch")
    policies = evaluate.cycle_policy(f"paper+{launch_agent}")
    assert isinstance(policies, WindowPolicies) and policies.sizes[1] == 23
    with pytest.raises(ValueError, match="is a DDCTLaunch-v0 agent"):
        evaluate.cycle_policy(launch_agent)
