"""Every notebook runs top to bottom in FAST mode (a failing cell or claim fails the test with the cell's error).

Figures go to a temporary folder so that a test run never overwrites the published figures in ``figures/``; the
executed notebook is checked for what a static page must not hold (widgets, pybullet's build-time line) and
for the numbers file the notebook records (notebook 04 is checked once it records numbers).
"""

import json

import nbformat
import pytest

from pitrepro.build.notebooks import run_notebook

# not in the quick tier; under pytest-xdist (--dist loadgroup) the notebooks run one after another on one worker
# (05 and 06 start process pools of their own) while the other worker runs the rest
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("notebooks")]

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"


@pytest.fixture(autouse=True)
def _figures_elsewhere(tmp_path, monkeypatch):
    monkeypatch.setenv("PITREPRO_FIGURES", str(tmp_path / "figures"))


def _run_and_check(name, tmp_path, needs_numbers=True):
    executed = nbformat.read(run_notebook(name, output_dir=tmp_path / "executed"), as_version=4)
    outputs = [o for c in executed.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if WIDGET_VIEW in o.get("data", {})], "a widget in a batch run"
    streams = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "pybullet build time" not in streams
    assert "You can open the visualizer" not in streams  # no live Meshcat server outside a live session
    numbers_file = tmp_path / "figures" / "numbers" / f"{name}.json"
    if needs_numbers or numbers_file.exists():
        data = json.loads(numbers_file.read_text())
        assert data["mode"] == "fast" and data["notebook"] == name
        assert len(data["numbers"]) >= 5
        assert all(claim["holds"] for claim in data["claims"])
    return executed


def test_01_pose_invariant_representation(tmp_path):
    _run_and_check("01_pose_invariant_representation", tmp_path)


def test_02_phase_and_lag_compensation(tmp_path):
    _run_and_check("02_phase_and_lag_compensation", tmp_path)


def test_03_adaptive_impedance_control(tmp_path):
    _run_and_check("03_adaptive_impedance_control", tmp_path)


def test_04_ergodic_search(tmp_path):
    _run_and_check("04_ergodic_search", tmp_path)


def test_05_wire_experiment(tmp_path):
    _run_and_check("05_wire_experiment", tmp_path)


def test_06_bulb_experiment(tmp_path):
    _run_and_check("06_bulb_experiment", tmp_path)


def test_07_real_robot(tmp_path):
    _run_and_check("07_real_robot", tmp_path)
