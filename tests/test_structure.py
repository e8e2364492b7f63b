"""The paper controller's tables stay exactly as they are, and each shared name has one definition.

``PAPER_CONTROLLER_SUMMARY`` holds ``ddct_gym.rollout.summarize(rollout(PaperController(),
suites.load(name)))`` for the ``paper`` and ``standard`` suites, recorded with the code of this
commit. Regenerate them (only when a change of the physics, the controller or the metrics is
meant to move them) with

    .venv/bin/python -c "from baselines import PaperController; from ddct_gym import suites; \\
    from ddct_gym.rollout import rollout, summarize; \\
    [print(n, summarize(rollout(PaperController(), suites.load(n)))) for n in ('paper', 'standard')]"
"""

import ast
from pathlib import Path

import pytest

from baselines import PaperController
from ddct_gym import suites
from ddct_gym.rollout import rollout, summarize

# summarize() of PaperController() on each suite (command in the module docstring).
PAPER_CONTROLLER_SUMMARY = {
    "paper": {
        "n": 2.0, "success_rate": 1.0, "peak_jerk_mean": 1.7939897714981945, "peak_jerk_max": 2.681958987954436,
        "rms_jerk_mean": 0.7752655667055514, "comfort_share": 1.0, "friction_work_mean": 878.0316889341605,
        "friction_work_norm_mean": 0.9214606687381384, "shift_duration_mean": 0.765,
        "torque_hole_mean": 17.32700303527303, "vdv_mean": 0.23168417385685974,
    },
    "standard": {
        "n": 40.0, "success_rate": 1.0, "peak_jerk_mean": 1.6331009453630756, "peak_jerk_max": 4.156168104008085,
        "rms_jerk_mean": 0.6817782672752469, "comfort_share": 1.0, "friction_work_mean": 1621.4013256499063,
        "friction_work_norm_mean": 2.4841753040581347, "shift_duration_mean": 0.74325,
        "torque_hole_mean": 36.097992848543505, "vdv_mean": 0.22610697490001225,
    },
}


@pytest.mark.parametrize("suite", sorted(PAPER_CONTROLLER_SUMMARY))
def test_paper_controller_tables_are_pinned(suite):
    summary = summarize(rollout(PaperController(), suites.load(suite)))
    expected = PAPER_CONTROLLER_SUMMARY[suite]
    assert set(summary) == set(expected)
    for key, value in expected.items():
        assert summary[key] == pytest.approx(value, rel=1e-9, abs=0.0), key


# ---------------------------------------------------------------------------------------------
# One definition of each name

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for p in ROOT.rglob("*.py") if not ({".venv", "build", "out"} & set(p.relative_to(ROOT).parts)))


def _definitions(name: str) -> list[str]:
    """Files that bind ``name`` at module level (assignment, def or class)."""
    found = []
    for path in SOURCES:
        for node in ast.parse(path.read_text()).body:
            targets = [t.id for t in getattr(node, "targets", []) if isinstance(t, ast.Name)]
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                targets.append(node.target.id)
            if isinstance(node, ast.FunctionDef | ast.ClassDef):
                targets.append(node.name)
            if name in targets:
                found.append(path.relative_to(ROOT).as_posix())
    return found


@pytest.mark.parametrize("name, home", [("CONTROL_DT", "ddct_gym/env.py"), ("COMFORT_JERK", "ddct_gym/env.py"),
                                        ("rollout", "ddct_gym/rollout.py"), ("TARGET_COMFORT", "ddct_gym/suites.py"),
                                        ("TARGET_BELOW_FRONT", "ddct_gym/suites.py"),
                                        ("controller_front", "baselines/paper_controller.py")])
def test_each_name_is_defined_once(name, home):
    assert _definitions(name) == [home]


def test_the_users_of_the_constants_hold_the_single_definitions():
    from analysis import front_curve
    from baselines import observations
    from ddct_gym import env, metrics

    assert metrics.COMFORT_JERK is env.COMFORT_JERK
    assert metrics.CONTROL_DT is env.CONTROL_DT and observations.CONTROL_DT is env.CONTROL_DT
    assert front_curve.TARGET_BELOW_FRONT is suites.TARGET_BELOW_FRONT
    assert front_curve.TARGET_COMFORT is suites.TARGET_COMFORT


def test_train_imports_no_private_names():
    tree = ast.parse((ROOT / "train.py").read_text())
    private = [alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
               for alias in node.names if alias.name.startswith("_")]
    assert not private
