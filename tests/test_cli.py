"""The command line: figures (failure reporting, name resolution), bench (JSON shape), configuration."""

import json
import subprocess
import sys

import pytest

from pitrepro import bench, config
from pitrepro.notebooks import find_notebook, list_notebooks


def _run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "pitrepro", *args], capture_output=True, text=True, env=env)


def test_figures_reports_the_failing_notebook_and_exits_non_zero(tmp_path):
    bad = tmp_path / "99_broken.py"
    bad.write_text("# %%\nx = 1\n\n# %%\nraise RuntimeError('deliberate failure in cell two')\n")
    result = _run("figures", "--fast", "--only", str(bad))
    assert result.returncode == 1
    assert "FAILED: 99_broken.py" in result.stderr
    assert "deliberate failure in cell two" in result.stderr


def test_figures_rejects_an_unknown_notebook():
    result = _run("figures", "--only", "no_such_notebook")
    assert result.returncode == 2 and "no unique notebook" in result.stderr


def test_notebooks_resolve_by_number_prefix_and_name():
    first = list_notebooks()[0]
    assert find_notebook(first.stem[:2]) == first
    assert find_notebook(first.stem) == first


def test_bench_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown benchmark"):
        bench.run(["no_such_bench"])
    assert _run("bench", "no_such_bench").returncode == 2


def test_bench_json_has_one_object_per_benchmark(monkeypatch):
    results = {"demo": {"median_us": 1.5, "p99_us": 3.0}}
    parsed = json.loads(bench.to_json(results))
    assert parsed == results
    assert "demo.median_us" in bench.format_table(results)


def test_time_calls_measures_something():
    figures = bench.time_calls(lambda: sum(range(1000)), n_calls=200, n_warmup=10)
    assert 0 < figures["median_us"] <= figures["p99_us"]
    with pytest.raises(ValueError):
        bench.time_calls(lambda: None, n_calls=0)


def test_fast_mode_flag(monkeypatch):
    monkeypatch.setenv("PITREPRO_FAST", "1")
    assert config.fast_mode() and config.pick(100, 3) == 3
    monkeypatch.setenv("PITREPRO_FAST", "0")
    assert not config.fast_mode() and config.pick(100, 3) == 100


def test_a_hung_cell_fails_the_run_instead_of_stalling(tmp_path):
    from pitrepro.notebooks import NotebookError, run_notebook

    slow = tmp_path / "98_slow.py"
    slow.write_text("# %%\nimport time\ntime.sleep(30)\n")
    with pytest.raises(NotebookError, match="98_slow.py stopped: CellTimeoutError"):
        run_notebook(str(slow), timeout=2, output_dir=tmp_path)
