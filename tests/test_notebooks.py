"""Every notebook runs top to bottom in FAST mode (a failing cell fails the test with the cell's error).

Figures go to a temporary folder so that a test run never overwrites the published figures in ``figures/``.
"""

import pytest

from pitrepro.notebooks import run_notebook


@pytest.fixture(autouse=True)
def _figures_elsewhere(tmp_path, monkeypatch):
    monkeypatch.setenv("PITREPRO_FIGURES", str(tmp_path / "figures"))


def test_01_pose_invariant_representation():
    run_notebook("01_pose_invariant_representation")


def test_02_phase_and_lag_compensation():
    run_notebook("02_phase_and_lag_compensation")


def test_03_adaptive_impedance_control():
    run_notebook("03_adaptive_impedance_control")


def test_04_ergodic_search():
    run_notebook("04_ergodic_search")
