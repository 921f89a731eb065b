"""Sweep runner: the table does not depend on the executor or the number of workers; its report: Wilson
interval, summary, CSV and Markdown tables (:mod:`pitrepro.report`)."""

import concurrent.futures
import math

import numpy as np
import pytest

from helpers import dask_executor
from pitrepro.experiments.sweep import cells, run_sweep
from pitrepro.report import read_csv, summarize, wilson_interval, write_csv

CONDITIONS = ["replay", "policy_aic_moving"]
AMPLITUDES = [0.0, 6.0, 12.0]


def cheap_trial(condition, amplitude_deg, seed, scale=1.0):
    """A deterministic stand-in for a simulated run: success odds fall with the amplitude, forces grow."""
    rng = np.random.default_rng([seed, int(amplitude_deg * 1000), len(condition)])
    force = scale * (1.0 + amplitude_deg * rng.random()) * (3.0 if condition == "replay" else 1.0)
    success = bool(rng.random() > amplitude_deg / 20.0)
    return {"success": success, "failure": None if success else "stuck", "contact_force_p99_N": force,
            "time_to_seat_s": np.float64(4.0 + rng.random()) if success else None}


def failing_trial(condition, amplitude_deg, seed):
    if seed == 2:
        raise RuntimeError("simulation diverged")
    return {"success": True}


@pytest.mark.slow
def test_same_table_with_one_and_two_workers_and_threads(tmp_path):
    one = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 4, max_workers=1, progress=False)
    two = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 4, max_workers=2, progress=False,
                    csv_path=tmp_path / "sweep.csv")
    with concurrent.futures.ThreadPoolExecutor(3) as pool:
        threads = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 4, executor=pool, progress=False)
    serial = [{"condition": c, "amplitude_deg": a, "seed": s, **cheap_trial(c, a, s)}
              for c, a, s in cells(CONDITIONS, AMPLITUDES, 4)]
    assert one == two == threads
    assert [{k: (v.item() if isinstance(v, np.generic) else v) for k, v in r.items()} for r in serial] == one
    assert [(r["condition"], r["amplitude_deg"], r["seed"]) for r in one] == cells(CONDITIONS, AMPLITUDES, 4)
    assert read_csv(tmp_path / "sweep.csv") == two  # floats, bools and None survive the CSV exactly


def numerical_threads(condition, amplitude_deg, seed):
    """What a worker's numpy (through its BLAS) and its environment would use for threads."""
    import os

    from threadpoolctl import threadpool_info

    blas = [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]
    matrix = np.arange(40000.0).reshape(200, 200)
    return {"success": True, "blas_threads": max(blas), "n_blas": len(blas), "product": float((matrix @ matrix)[3, 5]),
            "openblas_env": os.environ.get("OPENBLAS_NUM_THREADS"), "omp_env": os.environ.get("OMP_NUM_THREADS")}


def test_the_default_pool_gives_each_worker_one_numerical_thread():
    # a pool runs one worker per core: a worker's own BLAS threads would only take cores from the other workers
    rows = run_sweep(numerical_threads, ["a"], [0.0], 3, max_workers=2, progress=False)
    assert all(row["n_blas"] >= 1 and row["blas_threads"] == 1 for row in rows)
    assert all(row["openblas_env"] == "1" and row["omp_env"] == "1" for row in rows)  # for libraries loaded later
    matrix = np.arange(40000.0).reshape(200, 200)
    assert all(row["product"] == float((matrix @ matrix)[3, 5]) for row in rows)


def test_trial_kwargs_reach_the_trial():
    rows = run_sweep(cheap_trial, ["a"], [3.0], [5, 7], executor=concurrent.futures.ThreadPoolExecutor(1),
                     progress=False, scale=2.0)
    assert [r["contact_force_p99_N"] for r in rows] == [2.0 * cheap_trial("a", 3.0, s)["contact_force_p99_N"]
                                                        for s in (5, 7)]


@pytest.mark.slow
def test_dask_executor_gives_the_same_table():
    with dask_executor() as executor:
        rows = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 3, executor=executor, progress=False)
    reference = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 3,
                          executor=concurrent.futures.ThreadPoolExecutor(1), progress=False)
    assert rows == reference


def test_a_failing_trial_fails_the_sweep_unless_its_error_is_recorded():
    with pytest.raises(RuntimeError, match="diverged"):
        run_sweep(failing_trial, ["a"], [0.0], 4, executor=concurrent.futures.ThreadPoolExecutor(2),
                  progress=False)
    with pytest.raises(RuntimeError, match="diverged"):  # only the named types are recorded
        run_sweep(failing_trial, ["a"], [0.0], 4, executor=concurrent.futures.ThreadPoolExecutor(2),
                  progress=False, record_errors=(KeyError,))
    rows = run_sweep(failing_trial, ["a"], [0.0], 4, max_workers=2, progress=False,
                     record_errors=(RuntimeError,))
    assert [r["success"] for r in rows] == [True, True, False, True]
    assert rows[2]["failure"] == "RuntimeError: simulation diverged"
    assert summarize(rows)[0]["successes"] == 3


@pytest.mark.parametrize("successes, n, low, high", [
    (0, 10, 0.0, 0.27753), (10, 10, 0.72247, 1.0), (5, 10, 0.23659, 0.76341), (48, 50, 0.86540, 0.98896)])
def test_wilson_interval_reference_values(successes, n, low, high):
    """The closed form with z = 1.959964, rounded to 5 decimals (5/10: the textbook 0.2366-0.7634)."""
    lo, hi = wilson_interval(successes, n)
    assert lo == pytest.approx(low, abs=1e-5) and hi == pytest.approx(high, abs=1e-5)


def test_wilson_interval_contains_the_rate_and_shrinks():
    for n in (5, 20, 80, 320):
        for k in range(0, n + 1, max(1, n // 7)):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
    widths = [np.subtract(*wilson_interval(n // 2, n)[::-1]) for n in (10, 40, 160)]
    assert widths[0] > widths[1] > widths[2]
    assert np.subtract(*wilson_interval(5, 10, 0.99)[::-1]) > np.subtract(*wilson_interval(5, 10)[::-1])


def test_summary_per_cell(tmp_path):
    rows = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 6, executor=concurrent.futures.ThreadPoolExecutor(2),
                     progress=False)
    summary = summarize(rows)
    assert [(s["condition"], s["amplitude_deg"]) for s in summary] == [(c, a) for c in CONDITIONS
                                                                       for a in AMPLITUDES]
    for cell in summary:
        group = [r for r in rows if (r["condition"], r["amplitude_deg"]) == (cell["condition"],
                                                                             cell["amplitude_deg"])]
        assert cell["n"] == 6 and cell["successes"] == sum(r["success"] for r in group)
        assert (cell["ci_low"], cell["ci_high"]) == wilson_interval(cell["successes"], 6)
        forces = [r["contact_force_p99_N"] for r in group]
        assert cell["force_median_N"] == pytest.approx(float(np.median(forces)))
        assert cell["force_max_N"] == max(forces)
    # the summary of the table read back from CSV is the same
    assert summarize(read_csv(write_csv(rows, tmp_path / "t.csv"))) == summary


def test_csv_round_trip_of_mixed_columns(tmp_path):
    rows = [{"a": 1, "b": 0.1 + 0.2, "c": None, "d": "x y"}, {"a": 2, "e": True, "b": math.pi}]
    path = write_csv(rows, tmp_path / "sub" / "t.csv")
    back = read_csv(path)
    assert back[0] == {"a": 1, "b": 0.1 + 0.2, "c": None, "d": "x y", "e": None}
    assert back[1] == {"a": 2, "b": math.pi, "c": None, "d": None, "e": True}


def test_bad_input():
    pool = concurrent.futures.ThreadPoolExecutor(1)
    with pytest.raises(ValueError, match="amplitudes"):
        run_sweep(cheap_trial, ["a"], [float("nan")], 2, executor=pool, progress=False)
    with pytest.raises(ValueError, match="amplitudes"):
        run_sweep(cheap_trial, ["a"], [-3.0], 2, executor=pool, progress=False)
    with pytest.raises(ValueError, match="must not be empty"):
        run_sweep(cheap_trial, [], [0.0], 2, executor=pool, progress=False)
    with pytest.raises(ValueError, match="seeds must not repeat"):
        run_sweep(cheap_trial, ["a"], [0.0], [1, 1], executor=pool, progress=False)
    with pytest.raises(ValueError, match="max_workers"):
        run_sweep(cheap_trial, ["a"], [0.0], 2, max_workers=0, progress=False)
    with pytest.raises(ValueError, match="must return a dict"):
        run_sweep(lambda c, a, s: 3.0, ["a"], [0.0], 1, executor=pool, progress=False)
    with pytest.raises(ValueError, match="seed different"):
        run_sweep(lambda c, a, s: {"seed": s + 1}, ["a"], [0.0], 1, executor=pool, progress=False)
    echo = run_sweep(lambda c, a, s: {"seed": s, "condition": c, "success": True}, ["a"], [0.0], 1,
                     executor=pool, progress=False)
    assert echo == [{"condition": "a", "amplitude_deg": 0.0, "seed": 0, "success": True}]
    with pytest.raises(ValueError, match="n must be"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)
    with pytest.raises(ValueError, match="no 'success'"):
        summarize([{"condition": "a", "amplitude_deg": 0.0, "seed": 0}])
    with pytest.raises(ValueError, match="empty"):
        write_csv([], "unused.csv")


def test_markdown_table():
    from pitrepro.report import markdown_table

    text = markdown_table([{"a": 0.25, "b": None, "c": "x|y"}, {"a": 1.0, "c": "z"}],
                          {"a": ("rate", ".0%"), "b": "force", "c": "why"})
    lines = text.splitlines()
    assert lines[0] == "| rate | force | why |" and lines[1] == "|---|---|---|"
    assert lines[2] == "| 25% | – | x\\|y |" and lines[3] == "| 100% | – | z |"
    with pytest.raises(ValueError, match="empty"):
        markdown_table([])


def test_success_figure_draws_the_summary(monkeypatch, tmp_path):
    """The figure of a sweep table shows each condition's success rates and Wilson bounds as summarised."""
    monkeypatch.setenv("PITREPRO_FIGURES", str(tmp_path))
    import matplotlib

    matplotlib.use("Agg")
    from pitrepro.plots.wire import wire_success_vs_disturbance

    rows = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 5, executor=concurrent.futures.ThreadPoolExecutor(2),
                     progress=False)
    fig = wire_success_vs_disturbance(rows, labels={"policy_aic_moving": "(d)", "replay": "(a)"},
                                      save="success")
    assert (tmp_path / "success.png").exists()
    ax_rate = fig.axes[0]
    lines = ax_rate.get_lines()
    assert [t.get_text().split(" ")[0] for t in fig.legends[0].get_texts()] == ["(d)", "(a)"]
    summary = {(s["condition"], s["amplitude_deg"]): s for s in summarize(rows)}
    drawn = [line for line in lines if len(line.get_xdata()) == len(AMPLITUDES) and line.get_marker() == "o"]
    assert len(drawn) == 2
    for line, condition in zip(drawn, ["policy_aic_moving", "replay"]):
        expected = [100 * summary[(condition, a)]["success_rate"] for a in AMPLITUDES]
        assert np.allclose(line.get_ydata(), expected)
    with pytest.raises(ValueError, match="not in the table"):
        wire_success_vs_disturbance(rows, labels={"nope": "x"})


def test_a_batch_sweep_shows_a_text_bar_with_its_count_and_none_when_asked(monkeypatch, capsys):
    from pitrepro import progress

    monkeypatch.setenv("PITREPRO_BATCH", "1")
    monkeypatch.setattr(progress, "DELAY", 0.0)
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        rows = run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 2, executor=pool, desc="cheap trials")
        err = capsys.readouterr().err
        assert len(rows) == 12
        final = [s for s in err.split("\r") if s.strip()][-1]
        assert final.startswith("cheap trials: 100%") and "12/12" in final and "trial" in final
        run_sweep(cheap_trial, CONDITIONS, AMPLITUDES, 2, executor=pool, progress=False)
        assert capsys.readouterr().err == ""
