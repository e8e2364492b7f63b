"""``evaluate.py --cycle``: cycle.csv with its columns, the report's section and a figure per cycle."""

from __future__ import annotations

import csv

import pytest

import evaluate
from ddct_gym.cycle_report import CYCLE_COLUMNS


def test_a_cycle_run_writes_its_table_report_and_figure(tmp_path):
    out = tmp_path / "eval"
    evaluate.main(["--policy", "paper", "--cycle", "wltc_3b[0:40]", "--cars", "2", "--out", str(out)])
    with (out / "cycle.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CYCLE_COLUMNS and len(rows) == 1
    row = rows[0]
    assert row["policy"] == "paper" and row["cycle"] == "wltc_3b[0:40]" and row["cars"] == "2"
    assert row["launches"] == "2" and int(row["shifts"]) >= 6 and float(row["success_rate"]) == 1.0
    assert 0.0 < float(row["trace_rmse_kmh"]) < 2.0 and float(row["friction_work_kj"]) > 10.0
    report = (out / "report.md").read_text()
    assert "## Drive cycles" in report and "python evaluate.py --policy paper --cycle wltc_3b[0:40] --cars 2" in report
    assert "- paper on wltc_3b[0:40]: failed windows: none; highest peak jerks: car " in report
    assert (out / "cycle_wltc_3b_0_40.png").stat().st_size > 10_000
    with pytest.raises(SystemExit):  # the same --out again, without --overwrite
        evaluate.main(["--policy", "paper", "--cycle", "wltc_3b[0:40]", "--cars", "1", "--out", str(out)])


@pytest.mark.parametrize("argv, match", [
    (["--cycle", "wltc_9"], "unknown drive cycle"), (["--cycle", "wltc_3b", "--cars", "0"], "--cars"),
    (["--cycle", "wltc_3b", "--policy", "launch"], "drives launches"),
    (["--cycle", "wltc_3b", "--policy", "agents/pretrained/ppo_plan"], "shift-frame"),
])
def test_bad_cycle_runs_are_refused_before_any_work(tmp_path, capsys, argv, match):
    with pytest.raises(SystemExit) as e:
        evaluate.main([*argv, "--out", str(tmp_path / "eval")])
    assert e.value.code == 2 and match in capsys.readouterr().err
