"""Inputs the tools refuse before any work, with one line naming the file, flag or key: output
folders that would delete an input or mix two runs, files that would load as something else."""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

import pytest
from test_hardening_tools import make_agent

import evaluate
import train


def _error(capsys, call, *args) -> str:
    with pytest.raises(SystemExit) as e:
        call(*args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    return err


def _stub_policies(monkeypatch) -> None:
    """Policy specs that 'load' without RLlib or weights: the checks of --out are what is tested."""
    monkeypatch.setattr(evaluate, "make_policy", lambda spec, trust_pickles=False: (None, None, {}))


# ------------------------------------------------------------------------------- data loss
def test_overwrite_never_clears_an_rllib_checkpoint_it_evaluates(tmp_path, capsys, monkeypatch):
    _stub_policies(monkeypatch)
    run = tmp_path / "run"
    (run / "ckpt").mkdir(parents=True)
    (run / "ckpt" / "ddct_policy.pth").write_text("weights")
    err = _error(capsys, evaluate.main, ["--policy", f"rllib:{run / 'ckpt'}", "--suite", "paper", "--out", str(run),
                                         "--overwrite"])
    assert err.startswith("evaluate.py: error: --out") and str(run / "ckpt") in err and "an input" in err
    assert (run / "ckpt" / "ddct_policy.pth").read_text() == "weights"


def test_overwrite_never_clears_a_suite_file_it_reads(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    suite = out / "mine.json"
    suite.write_text(json.dumps([{"shift": "1-2", "pedal": 0.3, "seed": 1}]))
    err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", str(suite), "--out", str(out), "--overwrite"])
    assert str(suite) in err and suite.exists()


def test_train_overwrite_never_clears_the_init_from_folder(tmp_path, capsys):
    start = tmp_path / "o" / "start"
    make_agent(start)
    err = _error(capsys, train.parse_args, ["--agent", "plain", "--init-from", str(start), "--out",
                                            str(tmp_path / "o"), "--overwrite"])
    assert err.startswith("train.py: error: --out") and str(start) in err and "an input" in err
    assert (start / "policy.pth").exists()


def test_train_overwrite_never_clears_its_hyperparameter_file(tmp_path, capsys):
    hp = tmp_path / "o" / "hp.yml"
    hp.parent.mkdir()
    hp.write_text(train.preset_path("ppo", "plain").read_text())
    err = _error(capsys, train.parse_args, ["--agent", "plain", "--hyperparams", str(hp), "--out", str(hp.parent),
                                            "--overwrite"])
    assert str(hp) in err and hp.exists()


def test_a_second_evaluation_into_a_locked_out_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.csv").write_text("the first run's")
    fd = os.open(out, os.O_RDONLY)  # as the first run holds it
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", "paper", "--out", str(out), "--overwrite"])
    finally:
        os.close(fd)
    assert "another run is writing into this folder" in err and str(out) in err
    assert (out / "metrics.csv").read_text() == "the first run's"
    evaluate.main(["--policy", "ramp", "--suite", "paper", "--out", str(out), "--overwrite"])  # free again
    assert (out / "report.md").exists() and "the first run's" not in (out / "metrics.csv").read_text()


@pytest.mark.parametrize("tool", ["evaluate", "train"])
def test_an_out_below_a_file_is_a_one_line_error(tmp_path, capsys, tool):
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = str(afile / "sub")
    if tool == "evaluate":
        err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", "paper", "--out", out])
    else:
        err = _error(capsys, train.parse_args, ["--out", out])
    assert f"--out {out} lies below the file {afile}" in err
    assert Path(afile).read_text() == "x"
